"""The task files of this distribution (the ``simassembly.tasks`` entry point names this package)."""
