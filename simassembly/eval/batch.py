"""The batch runner: groups of trials, each kept in its trial store, all on one pool.

Every command that runs trials (``run``, ``compare``, ``regress``, the two sweeps) hands :func:`run_batches`
its :class:`Batch` es: a task as read, a run spec, the cells it varies (a sweep's levels; one plain cell
elsewhere) and the store that keeps the records (``eval/store.py``; ``None``: nothing kept). The runner
skips what a store already holds, builds the jobs from the spec, runs them on the pool, and saves the store
after every trial; an interrupt or a failure keeps every trial that finished. Resume, refusal of another
run's store and atomic writes live in the store; the order of jobs and the saving live here.
"""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field

from ..tasks import TaskSpec
from .runner import TrialJob, TrialPool
from .spec import RunSpec
from .store import Record, TrialStore, cell_key
from .trial import TrialResult


@dataclass(frozen=True)
class Cell:
    """One point of a batch's grid: what its records carry (``record``, e.g. ``{"mm": 5.0, "deg": 0.0}``) and
    what it changes of the batch's spec (``spec``, fields of :class:`RunSpec`, e.g. its policy options)."""

    record: Mapping[str, object] = field(default_factory=dict)
    spec: Mapping[str, object] = field(default_factory=dict)


def trial_record(cell: Cell, result: TrialResult) -> Record:
    """The default record of a trial: the cell's values and every field of the result."""
    return {**cell.record, **result.to_json()}


@dataclass(eq=False)
class Batch:
    """The trials ``spec.seeds`` x ``cells`` of one task, kept in ``store``."""

    task: TaskSpec
    spec: RunSpec
    store: TrialStore | None = None
    cells: Sequence[Cell] = (Cell(),)
    encode: Callable[[Cell, TrialResult], Record] = trial_record
    label: str = ""  # how the command names the batch (a compare row, a gate row)
    results: dict[tuple, TrialResult] = field(default_factory=dict)  # (cell index, seed) -> what ran in this call

    def __post_init__(self) -> None:
        if self.task.name != self.spec.task:
            raise ValueError(f"Batch: spec.task {self.spec.task!r} is not the task {self.task.name!r}")
        if not self.cells:
            raise ValueError("Batch: no cells")

    def cell_spec(self, cell: Cell) -> RunSpec:
        return dataclasses.replace(self.spec, **cell.spec) if cell.spec else self.spec

    def pending(self, video=None) -> Iterator[tuple[TrialJob, int]]:
        """The jobs the store lacks, with their cell's index, cell by cell in seed order."""
        for i, cell in enumerate(self.cells):
            spec = self.cell_spec(cell)
            for seed in self.spec.seeds:
                if self.store is None or self.store.get(seed, **cell.record) is None:
                    yield TrialJob(self.task, spec, seed, video), i

    @property
    def size(self) -> int:
        """How many trials the batch asks for (its seeds times its cells)."""
        return self.spec.trials * len(self.cells)

    def have(self) -> int:
        """How many of the batch's trials its store holds already (counted from the store: a batch of a billion
        seeds costs nothing up front)."""
        if self.store is None:
            return 0
        axes = self.store.axes
        cells = {cell_key(c.record, axes) for c in self.cells}
        return sum(rec["seed"] in self.spec.seeds and cell_key(rec, axes) in cells for rec in self.store.records)


OnResult = Callable[[Batch, Cell, TrialResult], None]


def run_batches(batches: Sequence[Batch], pool: TrialPool, on_result: OnResult | None = None, video=None,
                progress: str | None = None) -> int:
    """Run every trial the batches' stores lack on ``pool``; returns how many ran.

    After each trial its record goes into its batch's store, ``on_result(batch, cell, result)`` runs (it may
    update ``store.extra``, or raise to stop the batch), and the store is saved atomically, whatever
    ``on_result`` did. An interrupt, a worker's death or what ``on_result`` raised propagates; every trial
    that ended before it is saved.
    """
    owner: dict[TrialJob, tuple[Batch, int]] = {}
    have = sum(b.have() for b in batches)

    def jobs() -> Iterator[TrialJob]:
        for b in batches:
            for job, i in b.pending(video):
                owner[job] = (b, i)
                yield job

    total = sum(b.size for b in batches)
    bar = None
    if progress and total > have:
        from tqdm import tqdm

        bar = tqdm(total=total, initial=have, desc=progress, unit="trial", file=sys.stderr)
    ran = 0
    ok = sum(bool(rec.get("success")) for b in batches if b.store is not None for rec in b.store.records)

    def record(job: TrialJob, r: TrialResult) -> None:
        nonlocal ran, ok
        b, i = owner.pop(job)
        cell = b.cells[i]
        b.results[i, r.seed] = r
        ran, ok = ran + 1, ok + r.success
        if bar is not None:
            bar.update(1)
            bar.set_postfix_str(f"{ok}/{have + ran} ok")
        if b.store is not None:
            b.store.add(b.encode(cell, r))
        try:
            if on_result is not None:
                on_result(b, cell, r)
        finally:
            if b.store is not None:
                b.store.save()

    try:
        pool.run(jobs(), record)
    except BaseException:  # an interrupt can land between a trial's record and its save: save every store again
        for b in batches:
            if b.store is not None:
                try:
                    b.store.save()
                except OSError as exc:
                    print(f"error: cannot write {b.store.path}: {exc}", file=sys.stderr)
        raise
    finally:
        if bar is not None:
            bar.close()
    return ran
