"""The trial store: one on-disk format for every batch of trials that is kept (a run's results file, compare's
cache, the sweeps' committed trials).

A store is one JSON file::

    {"schema": "simassembly.trials", "schema_version": 2,
     "identity": {...}, "identity_sha256": "...",        # what the trials depend on (eval/spec.py)
     "axes": ["sensor_noise_scale"],                     # the fields each record carries beside its seed
     ...                                                 # what the writer adds (a run's summary)
     "trials": [
     {...},                                              # one record a line: diffs of a committed store stay readable
     ]}

It is replaced atomically after every trial (readers see the old file or the new, never half), so an interrupted
batch keeps what finished. A store whose identity differs from the batch's is refused (``on_mismatch="refuse"``,
a :class:`~simassembly.errors.ConfigError` naming each differing key) or started over (``"discard"``, a cache).
Files of schema 1 (written before this format: a run's ``config``, a sweep's ``key``, compare's cache entries)
are read through :func:`migrate`, the one step from the old layouts, or refused with a message that says how
to start over. Two processes never write one store: :meth:`TrialStore.open` takes the store's lock
(``outputs.ResultsLock``, an ``flock`` the kernel drops when a process dies) and the second is refused.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path

from ..errors import ConfigError
from ..outputs import ResultsLock, replace_atomically, to_standard_json
from .spec import identity_diff, identity_sha256

SCHEMA = "simassembly.trials"
SCHEMA_VERSION = 2

_HEADER = ("schema", "schema_version", "identity", "identity_sha256", "axes")
Record = dict  # one trial as JSON values: at least "seed", and a value for every axis
Decode = Callable[[object, str], Record]  # (raw record, where) -> the record, validated; ConfigError names a bad one


def cell_key(cell: Mapping[str, object], axes: Sequence[str]) -> tuple:
    """A record's (or a batch cell's) values on ``axes``, hashable: where it lies in a store's grid."""
    return tuple(_hashable(cell.get(a)) for a in axes)


def record_key(record: Mapping[str, object], axes: Sequence[str]) -> tuple:
    """What one record is: its value on every axis, then its seed."""
    return (*cell_key(record, axes), record["seed"])


def _hashable(v: object) -> object:
    return tuple(_hashable(x) for x in v) if isinstance(v, (list, tuple)) else v


class TrialStore:
    """The records of one identity in one file; see the module docstring for the format."""

    def __init__(self, path: Path, identity: Mapping[str, object], axes: Sequence[str] = (),
                 records: Iterable[Record] = (), extra: Mapping[str, object] | None = None) -> None:
        self.path = Path(path)
        self.identity = dict(identity)
        self.axes = tuple(axes)
        self.extra = dict(extra or {})  # what this writer adds to the header
        self.stored: dict[str, object] = {}  # what the file's header held beside the schema's keys, as read
        self._records: dict[tuple, Record] = {}
        for r in records:
            self.add(r)
        self._lock: ResultsLock | None = None

    # ------------------------------------------------------------------------- reading
    @classmethod
    def open(cls, path: Path | str, identity: Mapping[str, object], axes: Sequence[str] = (), decode: Decode | None = None,
             fresh: bool = False, on_mismatch: str = "refuse", what: str = "--out", lock: bool = True,
             migrate_v1: Callable[[dict], dict] | None = None) -> TrialStore:
        """The store at ``path`` for ``identity``: its records (none if absent, or with ``fresh``), each through
        ``decode``. ``on_mismatch``: ``"refuse"`` a file of another identity or ``"discard"`` its records.
        ``migrate_v1``: how this kind's schema-1 files map to today's (:func:`migrate`). ``lock``: hold the
        store's lock file until :meth:`close`."""
        if on_mismatch not in ("refuse", "discard"):
            raise ValueError(f"on_mismatch {on_mismatch!r}: one of refuse, discard")
        store = cls(Path(path), identity, axes)
        if lock:
            store._acquire(what)
        try:
            if not fresh and store.path.exists():
                store._read(decode, on_mismatch, what, migrate_v1)
        except BaseException:
            store.close()
            raise
        return store

    def _read(self, decode: Decode | None, on_mismatch: str, what: str, migrate_v1) -> None:
        shown = f"{what} {str(self.path)!r}"
        try:
            raw = json.loads(self.path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ConfigError(f"{shown}: not readable JSON ({exc}); move it away or pass --fresh to start over") from None
        if not isinstance(raw, dict) or not isinstance(raw.get("trials"), list):
            raise ConfigError(f"{shown}: not a simassembly trial store (expected an object with 'trials'); "
                              "move it away or pass --fresh to start over")
        raw = migrate(raw, shown, migrate_v1)
        self.stored = {k: v for k, v in raw.items() if k not in _HEADER and k != "trials"}
        diff = identity_diff(raw["identity"], self.identity)
        if diff:
            if on_mismatch == "discard":
                return
            raise ConfigError(f"{shown} holds trials of another run ({'; '.join(diff)}); they are not comparable: "
                              "pass --fresh to discard them, or give another path")
        if list(raw.get("axes", [])) != list(self.axes):
            raise ConfigError(f"{shown}: its records vary {raw.get('axes')}, this batch varies {list(self.axes)}")
        for i, t in enumerate(raw["trials"]):
            where = f"{shown}: trials[{i}]"
            rec = decode(t, where) if decode is not None else _plain_record(t, where)
            if record_key(rec, self.axes) in self._records:
                raise ConfigError(f"{where}: seed {rec['seed']} appears twice"
                                  + (f" at {', '.join(f'{a}={rec[a]!r}' for a in self.axes)}" if self.axes else ""))
            self.add(rec)

    # ------------------------------------------------------------------------- records
    def add(self, record: Record) -> None:
        """Keep ``record`` (replacing one of the same axes and seed)."""
        self._records[record_key(record, self.axes)] = record

    def discard(self, keep: Callable[[Record], bool]) -> None:
        """Forget the records ``keep`` rejects (e.g. infrastructure failures, which run again)."""
        self._records = {k: r for k, r in self._records.items() if keep(r)}

    def get(self, seed: int, **cell: object) -> Record | None:
        return self._records.get((*cell_key(cell, self.axes), seed))

    def __contains__(self, key: tuple) -> bool:
        return key in self._records

    def __len__(self) -> int:
        return len(self._records)

    @property
    def records(self) -> list[Record]:
        """Every record, ordered by axes then seed."""
        return [self._records[k] for k in sorted(self._records, key=_sort_key)]

    # ------------------------------------------------------------------------- writing
    def document(self) -> dict:
        return {"schema": SCHEMA, "schema_version": SCHEMA_VERSION, "identity": self.identity,
                "identity_sha256": identity_sha256(self.identity), "axes": list(self.axes), **self.extra,
                "trials": self.records}

    def save(self) -> None:
        """Replace the file atomically with the store as it is now."""
        doc = to_standard_json(self.document())
        trials = doc.pop("trials")
        head = json.dumps(doc, indent=1, allow_nan=False)[:-2]  # the header's object, open for "trials"
        lines = ",\n".join(json.dumps(t, allow_nan=False) for t in trials)
        text = f"{head},\n \"trials\": [\n{lines}\n]}}\n" if trials else f"{head},\n \"trials\": []\n}}\n"
        replace_atomically(self.path, lambda f: f.write(text))

    # ------------------------------------------------------------------------- the lock
    def _acquire(self, what: str) -> None:
        try:
            self._lock = ResultsLock(self.path).acquire()
        except ConfigError as exc:
            raise ConfigError(f"{what}: {exc}") from None

    def close(self) -> None:
        """Let go of the store's lock (the file stays as last saved)."""
        lock, self._lock = self._lock, None
        if lock is not None:
            lock.release()

    def __enter__(self) -> TrialStore:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _sort_key(key: tuple) -> tuple:
    return tuple((0, v) if isinstance(v, (int, float)) else (1, str(v)) for v in key)


def _plain_record(t: object, where: str) -> Record:
    if not isinstance(t, dict) or not isinstance(t.get("seed"), int) or isinstance(t.get("seed"), bool) or t["seed"] < 0:
        raise ConfigError(f"{where} = {t!r}: expected an object with a non-negative integer 'seed'")
    return t


def migrate(raw: dict, shown: str, migrate_v1: Callable[[dict], dict] | None) -> dict:
    """A store's document in today's schema: schema 2 as it is, schema 1 (no ``"schema"`` key, written before this
    format) through ``migrate_v1`` (which returns ``{"identity": ..., "trials": [...], ...}`` or raises a
    ConfigError saying why it cannot be read), anything else refused."""
    if raw.get("schema") == SCHEMA:
        version = raw.get("schema_version")
        if version != SCHEMA_VERSION:
            raise ConfigError(f"{shown}: trial store schema version {version!r}; this code reads {SCHEMA_VERSION} "
                              "(and version 1 files); use the simassembly that wrote it, or pass --fresh")
        if not isinstance(raw.get("identity"), dict):
            raise ConfigError(f"{shown}: its 'identity' is not an object; move it away or pass --fresh")
        return raw
    if "schema" in raw:
        raise ConfigError(f"{shown}: schema {raw['schema']!r} is not {SCHEMA!r}; move it away or pass --fresh")
    if migrate_v1 is None:
        raise ConfigError(f"{shown}: written by an earlier simassembly in a layout this store cannot read; "
                          "pass --fresh to start over")
    out = migrate_v1(raw)
    if not isinstance(out.get("identity"), dict) or not isinstance(out.get("trials"), list):
        raise ConfigError(f"{shown}: its earlier layout could not be read; pass --fresh to start over")
    return out
