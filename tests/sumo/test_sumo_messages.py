"""SUMO's messages go to each run's sumo.log, never to the console or a batch's progress bar."""

from ..conftest import run_cli
from .conftest import write_scenario


def test_a_batch_s_progress_carries_no_sumo_message(tmp_path, side_by_side):
    """The ego thrown off its lane, driven on to the network's end: SUMO warns of its
    emergency stop there, into the run's sumo.log (seen in the run alone), not the batch's
    stderr."""
    scenario = write_scenario(tmp_path, side_by_side, name="thrown", vy0=8.0, kind="none")
    run = run_cli("run", scenario, "-o", tmp_path / "run")
    assert run.returncode == 0, run.stderr
    assert "Warning: Vehicle 'ego' performs emergency stop" in (
        tmp_path / "run" / "sumo.log").read_text()
    assert "Warning" not in run.stderr, run.stderr
    experiment = tmp_path / "thrown_batch.toml"
    experiment.write_text(f'base = "{scenario.name}"\nruns = 2\nseed = 1\n\n[vary]\n'
                          '"sumo.seed" = {choice = [1, 2]}\n')
    batch = run_cli("batch", experiment, "-o", tmp_path / "batch")
    assert batch.returncode == 0, batch.stderr
    assert "Warning" not in batch.stderr, batch.stderr
