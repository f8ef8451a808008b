"""A folder postcrash writes is new, empty or its own: nothing a user made is deleted."""

import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from postcrash.cli import main
from postcrash.outputs import VIDEO_TAG, is_postcrash_video, write_records, write_table

from .conftest import SCENARIOS, snapshot


@pytest.fixture
def cli(capsys):
    """The command line's entry point in this process (tests/test_cli.py runs it as one)."""

    class Done:
        def __init__(self, returncode: int, stderr: str) -> None:
            self.returncode, self.stderr = returncode, stderr

    def run(*args) -> Done:
        returncode = main([str(a) for a in args])
        return Done(returncode, capsys.readouterr().err)

    return run

CASE1 = SCENARIOS / "paper_case1_generalized.toml"
EXPERIMENT = """base = "{base}"
runs = 4
seed = 1
[vary]
"collision.vy0" = {{uniform = [0.0, 20.0]}}
"""

# Every command that writes a folder (or the video's file), as a user would type it.
COMMANDS = {
    "run": ["run", CASE1],
    "tune": ["tune", CASE1],
    "optimal": ["optimal", SCENARIOS / "side_impact.toml"],
    "paper": ["paper"],
    "batch": ["batch", "{experiment}"],
}


def _args(command: str, tmp_path) -> list:
    experiment = tmp_path / "exp.toml"
    experiment.write_text(EXPERIMENT.format(base=CASE1))
    return [str(a).format(experiment=experiment) for a in COMMANDS[command]]


@pytest.mark.parametrize("command", COMMANDS)
def test_a_folder_of_the_users_is_refused_and_left_as_it_was(cli, tmp_path, command):
    own = tmp_path / "out" / "own"
    own.mkdir(parents=True)
    (own / "notes.txt").write_text("mine\n")
    (own / "data").mkdir()
    (own / "data" / "x.csv").write_text("1,2\n")
    before = snapshot(tmp_path / "out")
    r = cli(*_args(command, tmp_path), "-o", own)
    assert r.returncode == 2, r.stderr
    assert f"-o {own}: the folder holds files postcrash did not write" in r.stderr
    assert "data, notes.txt" in r.stderr and "Traceback" not in r.stderr
    assert snapshot(tmp_path / "out") == before
    # --overwrite does not make them postcrash's either.
    r = cli(*_args(command, tmp_path), "-o", own, "--overwrite")
    assert r.returncode == 2 and "postcrash did not write" in r.stderr
    assert snapshot(tmp_path / "out") == before


def test_a_users_file_in_a_previous_output_is_refused_and_kept(cli, tmp_path):
    out = tmp_path / "run"
    assert cli("run", CASE1, "-o", out, "--set", "duration=2").returncode == 0
    (out / "notes.txt").write_text("mine\n")
    before = snapshot(out)
    for extra in ([], ["--overwrite"]):
        r = cli("run", CASE1, "-o", out, *extra)
        assert r.returncode == 2
        assert "a previous `postcrash run` output with files postcrash did not write in it " \
            "(notes.txt)" in r.stderr
        assert snapshot(out) == before


def test_another_commands_output_needs_overwrite(cli, tmp_path):
    out = tmp_path / "run"
    assert cli("run", CASE1, "-o", out, "--set", "duration=2").returncode == 0
    before = snapshot(out)
    r = cli("tune", CASE1, "-o", out)
    assert r.returncode == 2
    assert "holds a previous `postcrash run` output; --overwrite replaces it" in r.stderr
    assert snapshot(out) == before
    r = cli("tune", CASE1, "-o", out, "--overwrite", "--set", "duration=2")
    assert r.returncode == 0, r.stderr
    assert json.loads((out / ".postcrash.json").read_text())["command"] == "tune"
    assert not (out / "metrics.json").exists() and (out / "control.toml").exists()


def test_an_empty_folder_and_a_new_one_are_written(cli, tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    for out in (empty, tmp_path / "a" / "new"):
        r = cli("run", CASE1, "-o", out, "--set", "duration=2")
        assert r.returncode == 0, r.stderr
        marker = json.loads((out / ".postcrash.json").read_text())
        assert marker == {"written_by": "postcrash", "command": "run",
                          "files": ["metrics.json", "scenario.json", "trajectory.parquet"]}


def test_a_video_that_is_not_postcrash_s_is_refused_and_kept(cli, tmp_path):
    clip = tmp_path / "clip.mp4"
    clip.write_bytes(b"\x00\x00\x00\x18ftypmp42 a user's own video")
    before = snapshot(tmp_path)
    for extra in ([], ["--overwrite"]):
        r = cli("video", SCENARIOS / "highway_case1.toml", "-o", clip, *extra)
        assert r.returncode == 2
        assert f"-o {clip}: a file postcrash did not write" in r.stderr
        assert snapshot(tmp_path) == before
    assert not is_postcrash_video(clip)
    clip.write_bytes(b"...." + f"comment\x00{VIDEO_TAG}".encode())
    assert is_postcrash_video(clip)


def test_tables_are_written_as_pyarrow_types_them(tmp_path):
    """write_table and write_records build their columns from buffers (pa.array imports
    pandas): the files read back as pa.table and Table.from_pylist would have made them."""
    columns = {"t": np.linspace(0.0, 1.0, 5), "n": np.arange(5),
               "every_other": np.arange(10.0)[::2],
               "f32": np.ones(5, dtype=np.float32)}
    write_table(tmp_path / "columns.parquet", columns)
    assert pq.read_table(tmp_path / "columns.parquet").equals(pa.table(columns))
    records = [{"a": "ego", "b": "car_1.ü", "x": 1.5, "k": 3, "flag": True, "maybe": None,
                "mixed": 1, "empty": "", "np": np.float64(0.5)},
               {"a": "", "b": "truck", "x": -2.0, "k": -1, "flag": False, "maybe": 2.0,
                "mixed": 2.5, "empty": "", "np": 1.0}]
    write_records(tmp_path / "records.parquet", records)
    assert pq.read_table(tmp_path / "records.parquet").equals(pa.Table.from_pylist(records))
