"""From CT surface meshes of the middle-ear ossicles to a linear 9-DOF model.

The package is a map of the pipeline (docs/design.md, "Layout"; its "Where the physics is
computed" maps each seed equation to its file):

* :mod:`pipeline.stages`: one module per stage, named after it (ingest 01,
  decimate 02, repair 03, layers 04, inertia 05, model 06, uq, check 07,
  export 08; sample_ct, the generated specimen), each a thin file wrapper;
* :mod:`pipeline.mesh`: triangle-mesh kernels (formats, topology, exact mass
  properties, repair, distances, the layers of eq. 4.2);
* :mod:`pipeline.anatomy`: the model frame, the landmarks, the ear side;
* :mod:`pipeline.dynamics`: the 9-DOF model (parameters and eq. 4.5, bodies,
  assembly of eq. 4.3/4.4, stability, modes, responses, state space, MJCF);
* :mod:`pipeline.inference`: parameter identification and uncertainty;
* :mod:`pipeline.report`: validation against measurements, figures, tables;
* :mod:`pipeline.core`: errors, files, units, specimen folders, the seed's and
  the species' tables.

:mod:`pipeline.cli` and :mod:`pipeline.cohort` only orchestrate.
"""

__version__ = "0.1.0"
