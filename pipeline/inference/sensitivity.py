"""Sobol first-order and total indices of one output over Saltelli's design (SALib ``analyze.sobol``).

The design is :func:`pipeline.inference.sampling.saltelli_u` (one group per
SPEC); the bootstrap of the 95 % confidence is seeded.
"""

import warnings

import numpy as np

from .sampling import salib_problem

#: Bootstrap resamples of SALib's confidence intervals, and their level.
SOBOL_RESAMPLES, SOBOL_CONF = 100, 0.95
#: An output whose sample standard deviation is below this times its mean is constant: indices 0.
CONSTANT_RTOL = 1e-12


def sobol_indices(inputs, y, seed_value):
    """First-order and total Sobol indices of one output over Saltelli's design (SALib, seeded bootstrap).

    Returns
    -------
    dict
        SPEC name -> {``S1``, ``S1_conf``, ``ST``, ``ST_conf``}; an output
        that does not vary gets zeros (``constant`` True); one with a value
        that is not finite gets None.
    """
    from SALib.analyze import sobol as sobol_analyze  # lazy: SALib (docs/design.md, Import costs)

    y = np.asarray(y, dtype=float)
    names = [r["name"] for r in inputs]
    if not np.isfinite(y).all():
        return None
    if not np.std(y) > CONSTANT_RTOL * max(abs(float(np.mean(y))), np.finfo(float).tiny):
        return {name: {"S1": 0.0, "S1_conf": 0.0, "ST": 0.0, "ST_conf": 0.0, "constant": True} for name in names}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = sobol_analyze.analyze(
            salib_problem(inputs),
            y,
            calc_second_order=False,
            num_resamples=SOBOL_RESAMPLES,
            conf_level=SOBOL_CONF,
            seed=int(seed_value),
        )
    return {
        name: {key: float(result[key][k]) for key in ("S1", "S1_conf", "ST", "ST_conf")} for k, name in enumerate(names)
    }
