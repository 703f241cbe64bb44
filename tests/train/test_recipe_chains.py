"""The long-run recipe's scheduler (``bench/default_model.py``, ``_run_chains`` and
``_run_together``): the ablations' train -> calibrate -> evaluate chains run k at a time, a freed
slot takes the next chain at once, and one chain's failure does not stop the others."""

import importlib.util
import sys
from pathlib import Path

import pytest

RECIPE = Path(__file__).resolve().parents[2] / "bench" / "default_model.py"


@pytest.fixture(scope="module")
def recipe():
    spec = importlib.util.spec_from_file_location("default_model_recipe", RECIPE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _job(journal: Path, name: str, *, after: str = "", code: int = 0) -> tuple[list[str], str]:
    """A command that waits until ``after`` is in ``journal`` (at most 60 s, else exits 3), then
    appends ``name`` and its OMP_NUM_THREADS to ``journal`` and exits ``code``."""
    script = (f"import os, time, pathlib\n"
              f"j = pathlib.Path({str(journal)!r}); end = time.monotonic() + 60\n"
              f"while {after!r} and {after!r} not in (j.read_text().split() if j.is_file() else []):\n"
              f"    if time.monotonic() > end: raise SystemExit(3)\n"
              f"    time.sleep(0.05)\n"
              f"open(j, 'a').write({name!r} + ' ' + os.environ.get('OMP_NUM_THREADS', 'all') + '\\n')\n"
              f"raise SystemExit({code})")
    return [sys.executable, "-c", script], name


def _lines(journal: Path) -> list[str]:
    return journal.read_text().split() if journal.is_file() else []


def test_a_freed_slot_takes_the_next_chain_while_the_long_one_runs(recipe, tmp_path):
    journal, log = tmp_path / "journal", {}
    # "long" ends only once "third" ran: a scheduler that made "third" wait for a free slot
    # behind it would fail here (exit 3 after 60 s), whatever the machine's speed
    long_chain = iter([_job(journal, "long", after="third")])
    short_chain = iter([_job(journal, "short1"), _job(journal, "short2")])
    third = iter([_job(journal, "third")])
    recipe._run_chains([long_chain, short_chain, third], 2, log)
    names = _lines(journal)[::2]
    assert names == ["short1", "short2", "third", "long"]
    assert set(_lines(journal)[1::2]) == {"1"}, "side by side, each job gets one torch thread"
    assert [e["exit"] for stage in ("long", "short1", "short2", "third") for e in log[stage]] == [0, 0, 0, 0]


def test_a_chain_makes_its_next_job_only_after_the_last_ended(recipe, tmp_path, monkeypatch):
    journal = tmp_path / "journal"
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)  # what a lone job inherits is the caller's

    def chain():
        yield _job(journal, "train")
        # what a calibration's name needs: the state the training left
        yield _job(journal, f"calibrate-after-{len(_lines(journal)) // 2}")

    recipe._run_chains([chain()], 2, {})
    assert _lines(journal) == ["train", "all", "calibrate-after-1", "all"], "one chain alone keeps all threads"


def test_a_failed_job_ends_its_own_chain_only(recipe, tmp_path):
    journal = tmp_path / "journal"
    failing = iter([_job(journal, "bad", code=1), _job(journal, "after-bad")])
    fine = iter([_job(journal, "good"), _job(journal, "good2")])
    later = iter([_job(journal, "later")])
    with pytest.raises(SystemExit, match=r"^stage bad failed$"):
        recipe._run_chains([failing, fine, later], 2, {})
    assert sorted(_lines(journal)[::2]) == ["bad", "good", "good2", "later"]


@pytest.mark.parametrize("code", [130, 143])
def test_a_stopped_job_starts_nothing_more(recipe, tmp_path, code):
    """Ctrl-C or the group's SIGTERM: the queued chains and the chain's next job wait for the rerun."""
    journal = tmp_path / "journal"
    stopped = iter([_job(journal, "stopped", code=code), _job(journal, "after-stopped")])
    queued = iter([_job(journal, "queued")])
    with pytest.raises(SystemExit, match=r"^stage stopped stopped: rerun to resume$"):
        recipe._run_chains([stopped, queued], 1, {})
    assert _lines(journal)[::2] == ["stopped"]


def test_jobs_run_together_all_start_at_once_and_every_problem_is_named(recipe, tmp_path):
    """``_run_together``: the trainings and evaluations that run as one group (each waits for a
    job listed after it, so any of them held back for a free slot would fail with exit 3)."""
    journal, log = tmp_path / "journal", {}
    jobs = [_job(journal, "a", after="c"), _job(journal, "b", after="a"), _job(journal, "c")]
    recipe._run_together(jobs, log)
    assert _lines(journal)[::2] == ["c", "a", "b"]
    assert set(_lines(journal)[1::2]) == {"1"}
    assert sorted(log) == ["a", "b", "c"] and all(log[s][0]["exit"] == 0 for s in log)

    # "halted" ends only after "bad" ran, so its stop cannot come before "bad" has started
    with pytest.raises(SystemExit, match=r"^stage bad failed; stage halted stopped: rerun to resume$"):
        recipe._run_together([_job(tmp_path / "j2", "bad", code=1),
                              _job(tmp_path / "j2", "halted", after="bad", code=143)], {})
    assert sorted(_lines(tmp_path / "j2")[::2]) == ["bad", "halted"]
