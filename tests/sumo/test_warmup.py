"""Batch runs from their traffic's saved state (sumo/warmup.py): the first 8 runs of
scenarios/experiments/multi_event.toml (two a controller), as scripts/bench_warmup.py cuts
it. That bench times the 40-run batch warm and cold and compares their results: SUMO 1.28's
state does not hold the sublane model's lateral state, so a warm run is not the cold run
(docs/sumo.md#warm-up-once)."""

import importlib.util
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from postcrash.scenario import load_scenario
from postcrash.sumo import warmup

REPO = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("bench_warmup",
                                               REPO / "scripts" / "bench_warmup.py")
bench = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bench)

RUNS = 8


@pytest.fixture(scope="module")
def batches(tmp_path_factory):
    """The first 8 runs warm, then again in another folder from the first one's states
    (their results: docs/sumo.md#warm-up-once)."""
    from postcrash.batch import run_batch

    folder = tmp_path_factory.mktemp("warmup")
    experiment = bench.cut_experiment(folder, RUNS, warmup=True, keep=False)
    run_batch(experiment, folder / "first", workers=2)
    again = experiment.read_text().replace(
        "[vary]", f'[vary]\n"sumo.warmup_cache" = {{choice = ["{folder / "first" / "warmup"}"]}}')
    experiment.with_name("again.toml").write_text(again)
    run_batch(experiment.with_name("again.toml"), folder / "again", workers=2)
    return folder


def test_the_batch_warms_up_once_a_seed(batches):
    """The warm batch's states: one a traffic seed drawn, none half-written; the second
    batch, given the first one's folder, makes none."""
    seeds = set(pq.read_table(batches / "first" / "results.parquet")
                .column("sumo.seed").to_pylist())
    states = sorted((batches / "first" / "warmup").glob("*.xml.gz"))
    assert len(states) == len(seeds) < RUNS
    assert not [p for p in states if p.name.startswith(".")]
    assert not list((batches / "again" / "warmup").glob("*.xml.gz"))


def test_a_state_is_named_by_what_the_traffic_depends_on(tmp_path):
    """The key changes with the seed and the impact's time, not with the impact or the
    controller."""
    def key(*sets):
        scenario = load_scenario(REPO / "scenarios" / "sumo_multi_event.toml", list(sets))
        command, _ = warmup.host.command(scenario, tmp_path, ["ego"], gui=False)
        return warmup.state_key(scenario, command, tmp_path, warmup.warmup_time(scenario))

    base = key()
    assert key("control.kind=brake", "collision.striker.speed=19.0") == base
    assert key("sumo.seed=7") != base
    assert key("collision.time=130.0") != base
    assert warmup.warmup_time(load_scenario(REPO / "scenarios" / "sumo_multi_event.toml",
                                            ["collision.enabled=false"])) is None
