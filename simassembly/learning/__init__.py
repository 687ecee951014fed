"""Learning code (torch): rotations, Vector Neuron layers, encoders, the two-step pose network.

Importing this package imports nothing heavy; import the submodules you need
(``simassembly.learning.twostep`` etc.), which import torch.
"""

__all__ = ["rotations", "vn", "encoders", "twostep"]
