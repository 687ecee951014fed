"""A peg-in-hole task family, its task file and a depth-sensor preset, added to simassembly by entry points."""
