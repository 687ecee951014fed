"""simassembly: the 2BY2 robot-assembly experiment in MuJoCo (UR5e + Robotiq 2F-85)."""

__version__ = "0.1.0"
