"""Sampling: the inputs' values from uniform variables, Monte-Carlo chunks and Saltelli's design.

Every input is a function of uniform variables u in (0, 1): an inverse CDF
(lognormal, normal) or a scale (uniform); a ``choice`` is a uniform cut at
the cumulative weights, which is how a discrete input enters Saltelli's
scheme (its indices are those of the reading). Quantiles come from plain
Monte-Carlo draws (numpy ``default_rng``; chunk k of a run draws from
``SeedSequence(seed).spawn`` child k, so a chunk's samples do not depend on
which machine draws them or in what order). Sobol first-order and total
indices come from Saltelli's scheme (SALib ``sample.sobol``, scrambled
Sobol' sequence with the seed; ``analyze.sobol`` with a seeded bootstrap for
the 95 % confidence), one group per SPEC.
"""

import warnings

import numpy as np
from scipy.special import ndtri

from ..core import units

#: u is kept this far inside (0, 1) so that an inverse CDF stays finite (|z| <= 7).
U_EPS = 1e-12
#: Samples per evaluation chunk: fixed, so chunk boundaries depend only on the sample count.
CHUNK = 1024


def variable_names(inputs):
    """(names of the uniform variables, their group = the SPEC's name), in input order."""
    names, groups = [], []
    for record in inputs:
        for k in range(record["dim"]):
            names.append(record["name"] if record["dim"] == 1 else f"{record['name']}[{'xyz'[k]}]")
            groups.append(record["name"])
    return names, groups


def monte_carlo_u(n, n_variables, seed_value, chunk):
    """Uniform draws (n, d) of Monte-Carlo chunk ``chunk``: ``SeedSequence(seed).spawn`` child ``chunk``."""
    child = np.random.SeedSequence(int(seed_value)).spawn(int(chunk) + 1)[int(chunk)]
    return np.random.default_rng(child).random((int(n), int(n_variables)))


def monte_carlo_chunks(n_samples, chunk=None):
    """(start, stop) of the chunks of n samples (:data:`CHUNK` each): a function of the sample count only."""
    chunk = CHUNK if chunk is None else int(chunk)
    return [(a, min(a + chunk, n_samples)) for a in range(0, n_samples, chunk)]


def saltelli_u(inputs, n_base, seed_value):
    """Saltelli's design (n_base (G + 2), d) on the unit cube, one group per input, without second order.

    The rows of SALib's ``sample.sobol`` (scrambled Sobol' sequence of 2d
    dimensions from scipy's ``qmc.Sobol`` with the seed; per base point the
    row A, one row per group with that group's columns taken from B, and
    the row B), built with array indexing instead of SALib's Python loop
    (``tests/test_uq.py`` checks the two are equal).
    """
    from scipy.stats import qmc  # lazy: scipy.stats (docs/design.md, Import costs)

    _, groups = variable_names(inputs)
    d = len(groups)
    base = qmc.Sobol(d=2 * d, scramble=True, seed=int(seed_value)).random(int(n_base))
    A, B = base[:, :d], base[:, d:]
    names = list(dict.fromkeys(groups))
    blocks = [A]
    for name in names:
        mixed = A.copy()
        columns = [j for j, g in enumerate(groups) if g == name]
        mixed[:, columns] = B[:, columns]
        blocks.append(mixed)
    blocks.append(B)
    return np.stack(blocks, axis=1).reshape(-1, d)


def saltelli_u_salib(inputs, n_base, seed_value):
    """The same design from SALib's ``sample.sobol`` itself (the reference of :func:`saltelli_u`)."""
    from SALib.sample import sobol as sobol_sample  # lazy: SALib (docs/design.md, Import costs)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return sobol_sample.sample(
            salib_problem(inputs), int(n_base), calc_second_order=False, scramble=True, seed=int(seed_value)
        )


def salib_problem(inputs):
    names, groups = variable_names(inputs)
    return {"num_vars": len(names), "names": names, "bounds": [[0.0, 1.0]] * len(names), "groups": groups}


def physical_values(inputs, u):
    """The inputs' values of uniform draws u (S, d).

    Returns
    -------
    list of ndarray
        Per input: (S,) factors, densities or fractions; (S, 3) displacements
        in m; (S,) int option indices of a choice.
    """
    u = np.clip(np.asarray(u, dtype=float), U_EPS, 1 - U_EPS)
    values, column = [], 0
    for record in inputs:
        block = u[:, column : column + record["dim"]]
        column += record["dim"]
        dist, p = record["dist"], record["params"]
        if dist == "lognormal":
            values.append(np.exp(p[0] * ndtri(block[:, 0])))
        elif dist == "uniform":
            values.append(p[0] + (p[1] - p[0]) * block[:, 0])
        elif dist == "normal":
            values.append(p[0] + p[1] * ndtri(block[:, 0]))
        elif dist == "normal_mm":
            values.append(units.mm_to_m(p[0]) * ndtri(block))
        elif dist == "choice":
            edges = np.cumsum(record["weights"])[:-1]
            values.append(np.searchsorted(edges, block[:, 0], side="right"))
        else:  # parse_spec admits nothing else
            raise ValueError(dist)
    return values
