"""A seeded slice of the fuzz campaign's first eight families (``make fuzz`` runs 3,200 cases): zero findings of every kind.

Each case mutates an input (STL, model-input JSON, specimen.toml, markups,
mesh geometry, command-line options), runs the command that reads it
in-process and judges the outcome (``fuzz/campaign.py``): no traceback, no
accepted garbage, nothing left behind by a refused run, one error line, no
numpy warning, strict JSON only, no hang. The last six families (numbers,
memory bombs, FIFOs, kills, concurrent runs, cavities) are sliced in
``tests/test_fuzz_families.py``.
"""

import sys

import pytest

from conftest import REPO

sys.path.insert(0, str(REPO / "fuzz"))
import campaign  # noqa: E402


@pytest.fixture(scope="module")
def base_input():
    return campaign.gp_model_input()


@pytest.mark.parametrize("family", campaign.FIRST_FAMILIES)
def test_a_seeded_slice_has_no_findings(family, base_input):
    # Indices far from the campaign's first ones, so the slice adds cases rather than repeating them.
    findings = []
    for index in range(10_000, 10_006):
        problems, what = campaign.run_case(family, index, base_input)
        findings += [f"{family} {index}: {what}: {p}" for p in problems]
    assert not findings, "\n".join(findings)


def test_the_judge_sees_a_traceback_and_garbage(monkeypatch, base_input, tmp_path):
    """The campaign's oracle can fail: a command that raises, and one that accepts garbage, are findings."""

    def broken(argv):
        raise RuntimeError("boom")

    monkeypatch.setattr(campaign, "main", broken)
    problems, _ = campaign.run_case("stl", 0, base_input)
    assert any(p.startswith("traceback") for p in problems)
    monkeypatch.setattr(campaign, "main", lambda argv: 0)
    # STL case 0 of kind 0 replaces a number by a bad token: accepting it is garbage.
    found = [campaign.run_case("stl", k, base_input)[0] for k in range(12)]
    assert any(any(p.startswith("garbage") for p in problems) for problems in found)
