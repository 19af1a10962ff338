"""Issue 21's last six fuzz families (fuzz/campaign.py): a case or two of each has no finding, and each new judge can fail.

``make fuzz`` runs 3,200 cases over all fourteen families (docs/testing.md); here a
few seeded cases of ``numbers``, ``memory_bomb``, ``fifo``, ``kill_after_swap``,
``concurrent`` and ``cavities`` that have no finding today, and the judges of the
new classes (``wrong``, ``memory``, a hang on a FIFO, an incomplete folder,
debris) shown to fail. The indices lie far from the campaign's first ones.
"""

import json
import os
import sys

import pytest

from conftest import REPO

sys.path.insert(0, str(REPO / "fuzz"))
import campaign  # noqa: E402


@pytest.fixture(scope="module")
def base_input():
    return campaign.gp_model_input()


def _findings(family, index, base_input):
    problems, what = campaign.run_case(family, index, base_input)
    return [f"{family} {index}: {what}: {p}" for p in problems]


# numbers: a specimen.toml key and mesh coordinates; memory_bomb: 10,001 target rows and a PLY's counts;
# fifo: a glTF's buffer and ingest's mesh; cavities: a separate piece wound inside out (repair turns it outward).
@pytest.mark.parametrize(
    "family, index",
    [
        ("numbers", 10_003),
        ("numbers", 10_005),
        ("memory_bomb", 10_000),
        ("memory_bomb", 10_004),
        ("fifo", 10_000),
        ("fifo", 10_002),
        ("cavities", 10_001),
    ],
)
def test_a_seeded_case_has_no_findings(family, index, base_input):
    findings = _findings(family, index, base_input)
    assert not findings, "\n".join(findings)


# A kill just after the new folder is swapped in, and a second run while the first waits there (3-5 s each).
@pytest.mark.parametrize("family, index", [("kill_after_swap", 10_002), ("concurrent", 10_001)])
def test_a_kill_at_the_swap_and_a_concurrent_run_have_no_findings(family, index, base_input):
    findings = _findings(family, index, base_input)
    assert not findings, "\n".join(findings)


@pytest.mark.slow
@pytest.mark.parametrize(
    "family, index",
    [("kill_after_swap", 10_011), ("kill_after_swap", 10_000), ("concurrent", 10_002), ("concurrent", 10_006)],
)
def test_more_kills_and_concurrent_runs_have_no_findings(family, index, base_input):
    findings = _findings(family, index, base_input)
    assert not findings, "\n".join(findings)


def test_the_cavities_judge_flags_a_wrong_volume(monkeypatch, base_input):
    """A repaired volume off by 0.1 % from the expectation is a ``wrong`` finding (here the expectation is made wrong)."""
    problems, what = campaign.run_case("cavities", 10_001, base_input)
    assert what.startswith("repair (c)") and not problems
    real = campaign.expected_volume
    monkeypatch.setattr(campaign, "expected_volume", lambda kind, volumes: real(kind, volumes) * 1.001)
    problems, _ = campaign.run_case("cavities", 10_001, base_input)
    assert any(p.startswith("wrong: repair (c)") for p in problems), problems


def test_the_expected_volumes_follow_the_pieces():
    """(a) outer - inner, (b) outer, (c) the sum, (d) outer - cavity + island, from each piece's own volume."""
    assert campaign.expected_volume("a", [10.0, 2.0]) == 8.0
    assert campaign.expected_volume("b", [10.0, 2.0]) == 10.0
    assert campaign.expected_volume("c", [10.0, 2.0]) == 12.0
    assert campaign.expected_volume("d", [10.0, 4.0, 1.0]) == 7.0


def test_a_command_blocked_on_a_fifo_is_a_hang(monkeypatch, base_input):
    """The watchdog ends a read blocked on a FIFO and the case is a ``hang`` (fifo 10002: ingest of a FIFO)."""

    def blocking(argv):
        with open(argv[1], "rb") as handle:  # blocks until the watchdog opens the other end
            handle.read()
        return 2

    monkeypatch.setattr(campaign, "FIFO_TIMEOUT_S", 0.3)
    monkeypatch.setattr(campaign, "main", blocking)
    problems, what = campaign.run_case("fifo", 10_002, base_input)
    assert "FIFO" in what and any(p.startswith("hang: blocked on a FIFO") for p in problems), problems


def test_the_memory_judge_flags_a_peak(monkeypatch, base_input):
    """A child whose peak resident memory passes MEMORY_RSS_MAX is a ``memory`` finding (here the bound is 1 byte)."""
    monkeypatch.setattr(campaign, "MEMORY_RSS_MAX", 1)
    problems, _ = campaign.run_case("memory_bomb", 10_001, base_input)
    assert any(p.startswith("memory: peak resident memory") for p in problems), problems


def test_an_incomplete_folder_and_debris_are_seen(tmp_path):
    """The kill and concurrent judges: a file the manifest does not list, a changed file, and .NAME.tmp-PID debris."""
    out = tmp_path / "out"
    out.mkdir()
    (out / "report.json").write_text("{}")
    import hashlib

    digest = hashlib.sha256(b"{}").hexdigest()
    (out / "manifest.json").write_text(json.dumps({"outputs": [{"path": "report.json", "sha256": digest}]}))
    assert campaign._complete(out) is None
    (out / "stapes.stl").write_bytes(b"half")
    assert "not in the manifest" in campaign._complete(out)
    os.unlink(out / "stapes.stl")
    (out / "report.json").write_text("{ }")
    assert "not the file the manifest lists" in campaign._complete(out)
    assert campaign._debris(out) == []
    (tmp_path / ".out.tmp-12345").mkdir()
    assert campaign._debris(out) == [".out.tmp-12345"]


def test_the_schedule_shares_the_cases_by_weight():
    """make fuzz's 3,200 cases: every family has cases, the subprocess families fewer, each index once."""
    schedule = campaign.schedule(3200)
    counts = {family: sum(f == family for f, _ in schedule) for family in campaign.FAMILIES}
    assert len(schedule) == len(set(schedule)) == 3200
    in_process = [counts[f] for f in campaign.FAMILIES if f not in campaign.SUBPROCESS_FAMILIES]
    assert max(in_process) - min(in_process) <= 1 and sum(counts.values()) == 3200
    assert min(in_process) > counts["memory_bomb"] > counts["concurrent"] == counts["kill_after_swap"] > 0
    assert campaign.schedule(5, ("fifo",)) == [("fifo", k) for k in range(5)]
