"""Mesh pairs: object pairs brought as mesh files, every robot annotation derived (docs/guides/own_objects.md, "Mesh pairs").

A *pair folder* holds A's and B's meshes in the assembled pose (``partA*``/``partB*`` or ``a.*``/``b.*``; OBJ,
STL, PLY or GLB) and an optional ``pair.toml`` (``config.py``). :func:`~.pair.load_pair` turns it into an
:class:`~simassembly.families.base.ObjectPair` of the ``mesh`` family (``families/mesh.py``), in the canonical
assembled frame, deriving what the file does not give, one module per step:

========================  ===========================================================================
``meshio``                part files and reading them
``units``                 unit/scale to metres; the size check (with the 2BY2 normalisation's hint)
``repair``                closed, outward-oriented solids, or a refusal naming the defect
``massprops``             mass, centre of mass, inertia from density or a given mass
``decompose``             convex collision pieces: exact plane cuts, else CoACD (``families/collision.py``)
``symmetry``              continuous / n-fold / none per part, as ``geometry.Symmetry``
``insertion``             the withdrawal direction and how far A is hemmed in along it
``frame``                 B's mount (table or wall) and the canonical frame
``gripper``, ``grasps``   the 2F-85's space around a grasp; antipodal grasps on A
``rest``                  stable rest poses on the table, or a stand made for A
``pair``                  the derivation in order, its cache, :class:`~.pair.PairSource` (a folder of pairs)
``export``, ``twobytwo``  writing procedural pairs as folders; reading the 2BY2 dataset's layout
``report``                what ``python -m simassembly.pairs inspect`` prints and draws
========================  ===========================================================================

This package sits beside ``families``: it imports the floors below and ``families`` only (never the simulator,
control, evaluation, tasks or a front end). Lengths in metres.
"""
