"""Bad and extreme inputs across every command and section, as a new user meets them: each
one exits 0 with finite records or exits 2 naming the key, never a traceback, and no file of
the user's is touched."""

import json
import math
import stat
import sys

import pyarrow.parquet as pq
import pytest

from postcrash.cli import main

from .conftest import REPO, SCENARIOS, run_cli, snapshot

CASE1 = str(SCENARIOS / "paper_case1_generalized.toml")
SIDE = str(SCENARIOS / "side_impact.toml")
SUMO = str(SCENARIOS / "sumo_case1.toml")
HIGHWAY = str(SCENARIOS / "highway_case1.toml")
NETWORKS = REPO / "networks"
SMALLEST_NORMAL = sys.float_info.min

# The user's folder: files a careless command could touch.
FILES = {
    "empty.toml": "",
    "bom.toml": '\ufeffname = "with-a-bom"\nduration = 2.0\n',
    "broken.toml": "[collision\nvx0 = 3\n",
    "unknown.toml": "[collision]\nvelocity = 3\n",
    "bad.net.xml": "not xml at all\n",
    "twice.toml": f"""name = "twice"
backend = "sumo"
duration = 5.0
[sumo]
network = "{NETWORKS / 'highway_3lane.net.xml'}"
routes = "{NETWORKS / 'highway_3lane.rou.xml'}"
end = 160.0
[[collision]]
vehicle = "ego"
time = 140.0
vy0 = 2.0
[[collision]]
vehicle = "ego"
time = 142.0
vy0 = 2.0
""",
    "runs0.toml": f'base = "{CASE1}"\nruns = 0\nseed = 1\n',
    "nokey.toml": f'base = "{CASE1}"\nruns = 3\nseed = 1\n'
                  '[vary]\n"collision.nothing" = {uniform = [0.0, 1.0]}\n',
    "exp.toml": f'base = "{CASE1}"\nruns = 3\nseed = 1\n'
                '[vary]\n"collision.vy0" = {uniform = [0.0, 1.0]}\n',
    "nobase.toml": 'runs = 3\nseed = 1\n',
    "a_file": "not a folder\n",
    "notes.txt": "mine\n",
}


def _no_ego_routes(folder):
    text = (NETWORKS / "highway_3lane.rou.xml").read_text()
    (folder / "noego.rou.xml").write_text(text.replace('"ego"', '"egg"'))


# (id, arguments, exit status, what stderr must name). "OUT" is the -o target in the folder.
CASES = [
    # run: the scenario file
    ("empty-toml", ["run", "empty.toml", "-o", "OUT", "--set", "duration=2"], 0, None),
    ("toml-with-bom", ["run", "bom.toml", "-o", "OUT"], 0, None),
    ("scenario-is-a-directory", ["run", "adir", "-o", "OUT"], 2, "Is a directory"),
    ("no-such-scenario", ["run", "missing.toml", "-o", "OUT"], 2, "no such file"),
    ("not-toml", ["run", "broken.toml", "-o", "OUT"], 2, "not valid TOML"),
    ("unknown-key", ["run", "unknown.toml", "-o", "OUT"], 2, "collision.velocity"),
    # run: --set
    ("set-nan", ["run", CASE1, "-o", "OUT", "--set", "collision.vy0=nan"], 2, "collision.vy0"),
    ("set-inf", ["run", CASE1, "-o", "OUT", "--set", "collision.vy0=inf"], 2, "collision.vy0"),
    ("set-minus-inf-duration", ["run", CASE1, "-o", "OUT", "--set", "duration=-inf"], 2,
     "duration"),
    ("set-nan-substep", ["run", CASE1, "-o", "OUT", "--set", "substep=nan"], 2, "substep"),
    ("set-no-value", ["run", CASE1, "-o", "OUT", "--set", "novalue"], 2, "section.key=value"),
    ("zero-duration", ["run", CASE1, "-o", "OUT", "--set", "duration=0"], 2, "duration"),
    ("zero-log-interval", ["run", CASE1, "-o", "OUT", "--set", "log_interval=0"], 2,
     "log_interval"),
    ("a-duration-beyond-memory", ["run", CASE1, "-o", "OUT", "--set", "duration=1e9"], 2,
     "duration"),
    ("zero-vx0", ["run", CASE1, "-o", "OUT", "--set", "collision.vx0=0"], 2, "collision.vx0"),
    ("unknown-kind", ["run", CASE1, "-o", "OUT", "--set", "control.kind=pid"], 2,
     "control.kind"),
    ("unknown-preset", ["run", CASE1, "-o", "OUT", "--set", 'vehicle.preset="nope"'], 2,
     "vehicle.preset"),
    ("unknown-tyres", ["run", CASE1, "-o", "OUT", "--set", 'model.tyres="bogus"'], 2,
     "model.tyres"),
    ("unknown-backend", ["run", CASE1, "-o", "OUT", "--set", 'backend="carla"'], 2, "backend"),
    # run: extreme physics, finite records
    ("a-mass-of-1e-300-kg", ["run", CASE1, "-o", "OUT", "--set", "vehicle.m=1e-300",
                             "--set", "duration=2"], 0, None),
    ("a-vy0-of-1e308", ["run", CASE1, "-o", "OUT", "--set", "collision.vy0=1e308"], 2,
     "collision.vy0"),
    ("a-wz0-of-1e3", ["run", CASE1, "-o", "OUT", "--set", "collision.wz0=1e3"], 2,
     "collision.wz0"),
    ("a-striker-of-2e6-kg", ["run", SIDE, "-o", "OUT", "--set", "collision.striker.mass=2e6",
                             "--set", "duration=3"], 0, None),
    ("a-striker-of-1e12-kg", ["run", SIDE, "-o", "OUT", "--set",
                              "collision.striker.mass=1e12", "--set", "duration=3"], 0, None),
    ("unknown-face", ["run", SIDE, "-o", "OUT", "--set", "collision.striker.face=top"], 2,
     "collision.striker.face"),
    # run: the output
    ("output-is-a-file", ["run", CASE1, "-o", "a_file"], 2, "is a file"),
    ("output-is-a-users-folder", ["run", CASE1, "-o", "."], 2, "postcrash did not write"),
    ("output-read-only", ["run", CASE1, "-o", "read_only"], 2, "read-only"),
    ("output-under-read-only", ["run", CASE1, "-o", "read_only/sub"], 2, "not writable"),
    # SUMO
    ("network-not-xml", ["run", SUMO, "-o", "OUT", "--set",
                         'sumo.network="{dir}/bad.net.xml"'], 2, "the file is not XML"),
    ("routes-are-a-network", ["run", SUMO, "-o", "OUT", "--set",
                              f'sumo.routes="{NETWORKS / "highway_3lane.net.xml"}"'], 2,
     "its root element is <net>"),
    ("routes-without-the-ego", ["run", SUMO, "-o", "OUT", "--set",
                                'sumo.routes="{dir}/noego.rou.xml"'], 2, "collision.vehicle"),
    ("two-collisions-on-one-vehicle", ["run", "twice.toml", "-o", "OUT"], 2, "collision[1]"),
    ("impact-before-the-start", ["run", SUMO, "-o", "OUT", "--set", "collision.time=-5"], 2,
     "collision.time"),
    ("impact-after-sumo-s-end", ["run", SUMO, "-o", "OUT", "--set", "collision.time=200"], 2,
     "collision.time"),
    ("window-beyond-sumo-s-end", ["run", SUMO, "-o", "OUT", "--set", "collision.time=175"], 2,
     "collision.time"),
    ("zero-sumo-step", ["run", SUMO, "-o", "OUT", "--set", "sumo.step_length=0"], 2,
     "sumo.step_length"),
    # highway-env
    ("highway-impact-past-the-episode", ["run", HIGHWAY, "-o", "OUT", "--set",
                                         "collision.time=1000"], 2, "collision.time"),
    ("unknown-environment", ["run", HIGHWAY, "-o", "OUT", "--set", 'highway.env="nope-v0"'],
     2, "highway.env"),
    # video, optimal, tune, paper, check
    ("video-of-the-model-backend", ["video", CASE1, "-o", "x.mp4"], 2, "backend"),
    ("video-not-mp4", ["video", HIGHWAY, "-o", "x.avi"], 2, ".mp4"),
    ("video-over-a-users-file", ["video", HIGHWAY, "-o", "notes.txt"], 2, ".mp4"),
    ("optimal-of-sumo", ["optimal", SUMO, "-o", "OUT"], 2, "backend"),
    ("tune-into-a-file", ["tune", CASE1, "-o", "a_file"], 2, "is a file"),
    ("paper-into-a-users-folder", ["paper", "-o", "."], 2, "postcrash did not write"),
    ("check-a-directory", ["check", "adir"], 2, "Is a directory"),
    ("check-a-window-beyond-sumo-s-end", ["check", SUMO, "--set", "collision.time=175"], 2,
     "collision.time"),
    # batch
    ("batch-workers-0", ["batch", "exp.toml", "-o", "OUT", "--workers", "0"], 2, "--workers"),
    ("batch-workers-negative", ["batch", "exp.toml", "-o", "OUT", "--workers", "-3"], 2,
     "--workers"),
    ("batch-unknown-vary-key", ["batch", "nokey.toml", "-o", "OUT"], 2, "collision.nothing"),
    ("batch-of-a-directory", ["batch", "adir", "-o", "OUT"], 2, "Is a directory"),
    ("batch-of-an-empty-toml", ["batch", "empty.toml", "-o", "OUT"], 2, "base"),
    ("batch-without-a-base", ["batch", "nobase.toml", "-o", "OUT"], 2, "base"),
    ("batch-of-no-runs", ["batch", "runs0.toml", "-o", "OUT"], 2, "runs"),
    ("batch-resume-of-nothing", ["batch", "exp.toml", "-o", "OUT", "--resume"], 2,
     "--resume"),
    ("batch-into-a-users-folder", ["batch", "exp.toml", "-o", "."], 2,
     "postcrash did not write"),
]


def _floats(value):
    if isinstance(value, float):
        yield value
    elif isinstance(value, dict):
        for v in value.values():
            yield from _floats(v)
    elif isinstance(value, list):
        for v in value:
            yield from _floats(v)


def _sound(x: float) -> bool:
    """Finite, and 0 or a normal float (a denormal such as 2e-323 is garbage, not a value)."""
    return math.isfinite(x) and (x == 0.0 or abs(x) >= SMALLEST_NORMAL)


@pytest.fixture
def user_folder(tmp_path):
    for name, text in FILES.items():
        (tmp_path / name).write_text(text, encoding="utf-8")
    _no_ego_routes(tmp_path)
    (tmp_path / "adir").mkdir()
    (tmp_path / "read_only").mkdir()
    (tmp_path / "read_only").chmod(stat.S_IRUSR | stat.S_IXUSR)
    yield tmp_path
    (tmp_path / "read_only").chmod(stat.S_IRWXU)


def test_the_list_is_long_and_covers_every_command():
    assert len(CASES) >= 40
    assert {args[0] for _, args, _, _ in CASES} == {"run", "video", "optimal", "tune",
                                                   "paper", "check", "batch"}


@pytest.mark.parametrize(("args", "status", "needle"), [c[1:] for c in CASES],
                         ids=[c[0] for c in CASES])
def test_a_bad_or_extreme_input(user_folder, args, status, needle, monkeypatch, capsys):
    """Through the command line's own entry point (what `postcrash` runs), in the user's
    folder; in this process, so that 57 cases cost seconds, not an interpreter's start each."""
    out = user_folder / "OUT"
    args = [str(out) if a == "OUT" else a.replace("{dir}", str(user_folder)) for a in args]
    before = snapshot(user_folder)
    monkeypatch.chdir(user_folder)
    returned = main(args)
    stderr = capsys.readouterr().err
    assert "Traceback" not in stderr, stderr
    assert returned == status, stderr
    if status == 2:
        assert "postcrash: error:" in stderr and needle in stderr, stderr
        assert snapshot(user_folder) == before  # nothing written, nothing touched
        return
    after = snapshot(user_folder)
    assert {k: v for k, v in after.items() if not k.startswith("OUT")} == before
    metrics = json.loads((out / "metrics.json").read_text())
    assert all(_sound(x) for x in _floats(metrics)), metrics
    if (out / "collisions.parquet").exists():
        rows = pq.read_table(out / "collisions.parquet").to_pylist()
        assert all(_sound(x) for x in _floats(rows)), rows


def test_the_command_exits_2_as_a_process_too(tmp_path):
    """The status a shell sees, for one case of the list."""
    r = run_cli("run", CASE1, "-o", tmp_path / "out", "--set", "collision.vy0=nan")
    assert r.returncode == 2 and "collision.vy0" in r.stderr
    assert list(tmp_path.iterdir()) == []
