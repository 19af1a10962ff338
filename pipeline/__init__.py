"""From CT surface meshes of the middle-ear ossicles to a linear 9-DOF model.

The package is a map of the pipeline (docs/design.md, "Stages"):

====  ==========  =========================================================
 NN   module      does
====  ==========  =========================================================
 01   ingest      read STL, merge vertices, convert to mm, report topology
====  ==========  =========================================================

Shared kernels: :mod:`pipeline.mesh.stl` (read/write), :mod:`pipeline.mesh.topology`
(edges, loops, components), :mod:`pipeline.mesh.massprops` (exact polyhedral
integrals), :mod:`pipeline.dynamics.rigidbody` (validity of an inertia tensor),
:mod:`pipeline.core.units` (the one place where units are converted),
:mod:`pipeline.core.files` (atomic writes, manifests), :mod:`pipeline.core.specimen`.
"""

__version__ = "0.1.0"
