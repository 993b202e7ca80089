"""The error boundary of every ``python -m tinav.*`` command (``tinav.cli``): one line, exit 2, checked before any work.

The entry points are run in-process through their ``__main__`` block (``runpy``), with every
expensive step replaced by a tripwire: a flag or output error must come before any of them.
"""

import gzip
import json
import math
import os
import runpy
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from tinav import cli
from tinav.data.episodes import DATASET_MARKER, DatasetFormatError
from tinav.errors import InputError
from tinav.io import atomic_write

REPO = Path(__file__).resolve().parents[1]


class WorkStarted(AssertionError):
    """Raised by a tripwire: the command started its work before refusing its input."""


@pytest.fixture
def tripwires(monkeypatch):
    """Replace the first expensive step of every command (Taichi, data generation, pretraining, house generation)."""

    def trip(*args, **kwargs):
        raise WorkStarted("the command started working before checking its input")

    # Every module that binds these names at import is imported first, so that a later test (a session fixture's
    # pretraining, say) never finds a tripwire left bound in a module first imported under this one.
    import tinav.agent.pretrain
    import tinav.agent.pretrain_rgb
    import tinav.data.generate
    import tinav.demo
    import tinav.eval
    import tinav.render
    import tinav.runtime
    import tinav.scene
    import tinav.sim  # noqa: F401

    monkeypatch.setattr(tinav.runtime, "init_taichi", trip)
    monkeypatch.setattr(tinav.data.generate, "generate_dataset", trip)
    monkeypatch.setattr(tinav.agent.pretrain, "pretrain", trip)
    monkeypatch.setattr(tinav.scene, "generate_scene", trip)


def run_main(module: str, argv, monkeypatch, capsys) -> tuple[object, str, str]:
    """Run ``python -m module *argv`` in this process; its exit status, stdout and stderr."""
    monkeypatch.setattr(sys, "argv", [module, *map(str, argv)])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # runpy: the module is already imported
        with pytest.raises(SystemExit) as e:
            runpy.run_module(module, run_name="__main__", alter_sys=True)
    out = capsys.readouterr()
    return e.value.code, out.out, out.err


def assert_one_line(code, err: str, *needles: str) -> None:
    # What a terminal shows: a progress bar rewritten with "\r" leaves only its last state.
    lines = [seg for line in err.split("\n") if (seg := line.split("\r")[-1]).strip()]
    assert code == 2 and len(lines) == 1 and lines[0].startswith("error: "), (code, err[-2000:])
    assert "Traceback" not in err
    for n in needles:
        assert n in lines[0], (n, lines[0])


# ---------------------------------------------------------------------------------------------
# The boundary itself
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "error, line",
    [
        (InputError("--x must be >= 1, got 0"), "error: --x must be >= 1, got 0"),
        (DatasetFormatError("a.json.gz: episode 3: field 'goals': missing"), "error: a.json.gz: episode 3: field 'goals': missing"),
        (SystemExit("ckpt.pt: no such file"), "error: ckpt.pt: no such file"),
        (SystemExit("error: already prefixed"), "error: already prefixed"),
        (PermissionError(13, "Permission denied", "/ro/x.json"), "error: /ro/x.json: Permission denied"),
        (InputError("first line\n  second line"), "error: first line; second line"),
    ],
)
def test_boundary_prints_one_line_and_exits_2(capsys, error, line):
    with pytest.raises(SystemExit) as e, cli.boundary():
        raise error
    assert e.value.code == 2
    assert capsys.readouterr().err == line + "\n"


def test_boundary_lets_bugs_and_exit_statuses_through(capsys):
    with pytest.raises(KeyError), cli.boundary():
        raise KeyError("a bug keeps its traceback")
    with pytest.raises(SystemExit) as e, cli.boundary():
        raise SystemExit(0)
    assert e.value.code == 0 and capsys.readouterr().err == ""


# ---------------------------------------------------------------------------------------------
# Every flag, before any work
# ---------------------------------------------------------------------------------------------
NOWHERE = "/nonexistent/tinav-data"  # never read: the flags are refused first
FLAG_CASES = [
    ("tinav.train", ["--data", NOWHERE, "--out", "OUT", "--threads", "0"], "--threads"),
    ("tinav.train", ["--data", NOWHERE, "--out", "OUT", "--max-candidates", "0"], "--max-candidates"),
    ("tinav.train", ["--data", NOWHERE, "--out", "OUT", "--lr", "-1"], "--lr"),
    ("tinav.train", ["--data", NOWHERE, "--out", "OUT", "--lr", "nan"], "--lr"),
    ("tinav.train", ["--data", NOWHERE, "--out", "OUT", "--epochs", "-2"], "--epochs"),
    ("tinav.train", ["--data", NOWHERE, "--out", "OUT", "--seed", "-1"], "--seed"),
    ("tinav.eval", ["--data", NOWHERE, "--out", "OUT/r.json", "--agent", "replay", "--episodes", "0"], "--episodes"),
    ("tinav.eval", ["--data", NOWHERE, "--out", "OUT/r.json", "--agent", "replay", "--episodes", "-1"], "--episodes"),
    ("tinav.eval", ["--data", NOWHERE, "--out", "OUT/r.json", "--agent", "replay", "--num-envs", "0"], "--num-envs"),
    ("tinav.eval", ["--data", NOWHERE, "--out", "OUT/r.json", "--agent", "replay", "--threads", "0"], "--threads"),
    ("tinav.eval", ["--data", NOWHERE, "--out", "OUT/r.json", "--agent", "replay", "--waypoint-follower"], "--waypoint-follower"),
    ("tinav.eval", ["--data", NOWHERE, "--out", "OUT/r.json", "--agent", "random", "--level", "low", "--waypoint-follower"], "--waypoint-"),
    ("tinav.eval", ["--data", NOWHERE, "--out", "OUT/r.json", "--agent", "random", "--level", "low", "--forward-turns", "3"], "--forward-"),
    ("tinav.eval", ["--data", NOWHERE, "--out", "OUT/r.json", "--agent", "forward", "--level", "low", "--forward-turns", "24"], "--forw"),
    ("tinav.data", ["generate", "--out", "OUT", "--preset", "tiny", "--seed", "-5"], "--seed"),
    ("tinav.data", ["generate", "--out", "OUT", "--preset", "tiny", "--workers", "0"], "--workers"),
    ("tinav.data", ["replay", NOWHERE, "--num-envs", "0"], "--num-envs"),
    ("tinav.data", ["stats", NOWHERE, "--splits", "val_unseen", "valid"], "--splits"),
    ("tinav.data", ["stats", NOWHERE, "--blind-starts", "-1"], "--blind-starts"),
    ("tinav.bench", ["render", "--house-kind", "v3"], "--house-kind"),
    ("tinav.demo", ["--data", NOWHERE, "--out", "OUT/d.mp4", "--size", "100000x100000"], "--size"),
    ("tinav.demo", ["--data", NOWHERE, "--out", "OUT/d.mp4", "--threads", "0"], "--threads"),
    ("tinav.demo", ["--data", NOWHERE, "--out", "OUT/d.mp4", "--seed", "-1"], "--seed"),
    ("tinav.views", ["--out", "OUT", "--size", "0"], "--size"),
    ("tinav.views", ["--out", "OUT", "--views", "0"], "--views"),
    ("tinav.bench", ["render", "--repeats", "0"], "--repeats"),
    ("tinav.bench", ["env", "--num-envs", "8", "0"], "--num-envs"),
    ("tinav.analysis", ["attention", "--checkpoint", "c.pt", "--data", NOWHERE, "--episodes", "0"], "--episodes"),
    ("tinav.analysis", ["compare", NOWHERE, "--base", "a", "--other", "b", "--data", NOWHERE, "--bootstrap", "0"], "--bootstrap"),
    ("tinav.agent.explain", ["--checkpoint", "c.pt", "--data", NOWHERE, "--out", "OUT", "--top", "0"], "--top"),
    ("tinav.agent.pretrain", ["--data", NOWHERE, "--out", "OUT", "--batch-size", "0"], "--batch-size"),
    ("tinav.agent.pretrain", ["--data", NOWHERE, "--out", "OUT", "--lr", "0"], "--lr"),
    ("tinav.agent.pretrain_rgb", ["--data", NOWHERE, "--out", "OUT", "--epochs", "0"], "--epochs"),
]


@pytest.mark.parametrize("module, argv, flag", FLAG_CASES, ids=[f"{m}:{f}:{a[-1]}" for m, a, f in FLAG_CASES])
def test_a_bad_flag_is_one_line_before_any_work(tripwires, monkeypatch, capsys, tmp_path, module, argv, flag):
    argv = [a.replace("OUT", str(tmp_path / "out")) for a in argv]
    code, _, err = run_main(module, argv, monkeypatch, capsys)
    assert_one_line(code, err, flag)
    assert not (tmp_path / "out").exists()


def test_demo_help_states_the_size_bound(monkeypatch, capsys):
    code, out, _ = run_main("tinav.demo", ["--help"], monkeypatch, capsys)
    assert code == 0 and "3840x2160" in out


# ---------------------------------------------------------------------------------------------
# Output paths, before any work, and no stray temporary file
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "module, argv",
    [
        ("tinav.eval", ["--data", NOWHERE, "--agent", "replay", "--out", "DIR"]),  # an existing folder
        ("tinav.eval", ["--data", NOWHERE, "--agent", "replay", "--out", "FILE/r.json"]),  # under a file
        ("tinav.train", ["--data", NOWHERE, "--out", "FILE"]),  # the run folder is a file
        ("tinav.train", ["--data", NOWHERE, "--out", "FILE/run"]),
    ],
)
def test_an_unwritable_output_is_refused_before_any_work(tripwires, monkeypatch, capsys, tmp_path, module, argv):
    (tmp_path / "DIR").mkdir()
    (tmp_path / "FILE").write_text("a file")
    argv = [str(tmp_path / a) if a.startswith(("DIR", "FILE")) else a for a in argv]
    code, _, err = run_main(module, argv, monkeypatch, capsys)
    assert_one_line(code, err, "--out")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["DIR", "FILE"] and not any((tmp_path / "DIR").iterdir())


def test_a_failed_atomic_write_leaves_no_temporary_file(tmp_path):
    (tmp_path / "r.json").mkdir()
    with pytest.raises(OSError):
        atomic_write(tmp_path / "r.json", "{}")
    assert [p.name for p in tmp_path.iterdir()] == ["r.json"]


# ---------------------------------------------------------------------------------------------
# Known errors while working
# ---------------------------------------------------------------------------------------------
def _dataset_copy(src: Path, dst: Path, edit=None) -> Path:
    """A copy of ``src``'s val_unseen split (``edit`` applied to its JSON) beside a copy of its houses."""
    shutil.copytree(src / "scenes", dst / "scenes")
    shutil.copy(src / DATASET_MARKER, dst / DATASET_MARKER)  # a complete dataset, but for the edit
    for name in ("val_unseen.json.gz", "val_unseen_gt.json.gz"):
        doc = json.loads(gzip.decompress((src / "val_unseen" / name).read_bytes()))
        if edit is not None and name == "val_unseen.json.gz":
            edit(doc)
        (dst / "val_unseen").mkdir(parents=True, exist_ok=True)
        (dst / "val_unseen" / name).write_bytes(gzip.compress(json.dumps(doc).encode()))
    return dst


def _episodes(data: Path) -> list[dict]:
    return json.loads(gzip.decompress((data / "val_unseen" / "val_unseen.json.gz").read_bytes()))["episodes"]


def _refuse_the_second_episode(data: Path, monkeypatch) -> tuple[int, int]:
    """Make the env refuse ``data``'s second val_unseen episode as it begins; the first two episode ids."""
    from tinav.envs.base import EpisodeVectorEnv

    first, second = [e["episode_id"] for e in _episodes(data)[:2]]
    step = EpisodeVectorEnv.step

    def refuse_second(self, actions):
        out = step(self, actions)
        if second in np.asarray(out[-1]["episode_id"]).tolist():
            raise InputError(f"episode {second}: refused")
        return out

    monkeypatch.setattr(EpisodeVectorEnv, "step", refuse_second)
    return first, second


def test_a_failing_episode_leaves_the_finished_ones_marked_partial(tiny_dataset, monkeypatch, capsys, tmp_path):
    first, second = _refuse_the_second_episode(tiny_dataset, monkeypatch)
    out = tmp_path / "r.json"
    argv = ["--data", tiny_dataset, "--out", out, "--agent", "replay", "--episodes", 3, "--num-envs", 1, "--threads", 1]
    code, _, err = run_main("tinav.eval", argv, monkeypatch, capsys)
    assert_one_line(code, err, f"episode {second}: refused")
    doc = json.loads(out.read_text(), parse_constant=lambda c: pytest.fail(f"non-finite {c} in the JSON"))
    assert doc["partial"] is True and f"episode {second}: refused" in doc["error"]
    assert [r["episode_id"] for r in doc["episodes"]] == [first]
    assert [p.name for p in tmp_path.iterdir()] == ["r.json"]


def _complete_eval(path: Path, episodes: int) -> str:
    text = json.dumps({"name": "kept", "metrics": {}, "episodes": [{"episode_id": i} for i in range(episodes)]})
    path.write_text(text)
    return text


def test_a_complete_eval_is_not_replaced_by_fewer_episodes(tripwires, monkeypatch, capsys, tmp_path):
    out = tmp_path / "r.json"
    kept = _complete_eval(out, 3)
    code, _, err = run_main("tinav.eval", ["--data", NOWHERE, "--out", out, "--agent", "replay", "--episodes", 2], monkeypatch, capsys)
    assert_one_line(code, err, "--out", "complete eval of 3 episodes", "--episodes 2")
    assert out.read_text() == kept and [p.name for p in tmp_path.iterdir()] == ["r.json"]
    # a partial document there is no complete eval: a shorter run may replace it
    out.write_text(json.dumps({"partial": True, "episodes": [{"episode_id": i} for i in range(3)]}))
    code, _, err = run_main("tinav.eval", ["--data", NOWHERE, "--out", out, "--agent", "replay", "--episodes", 2], monkeypatch, capsys)
    assert code == 2 and "complete eval" not in err


def test_a_failing_episode_writes_beside_a_complete_eval(tiny_dataset, monkeypatch, capsys, tmp_path):
    first, second = _refuse_the_second_episode(tiny_dataset, monkeypatch)
    out = tmp_path / "r.json"
    kept = _complete_eval(out, 3)
    argv = ["--data", tiny_dataset, "--out", out, "--agent", "replay", "--episodes", 3, "--num-envs", 1, "--threads", 1]
    code, _, err = run_main("tinav.eval", argv, monkeypatch, capsys)
    assert_one_line(code, err, f"episode {second}: refused", "r.partial.json", "is kept")
    assert out.read_text() == kept
    doc = json.loads((tmp_path / "r.partial.json").read_text())
    assert doc["partial"] is True and [r["episode_id"] for r in doc["episodes"]] == [first]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.json", "r.partial.json"]


def test_eval_with_the_waypoint_follower_acts_in_low_level_steps(tiny_dataset, predictor, tmp_path):
    from tinav.eval import EvalConfig, main

    runs = {}
    for follow in (False, True):
        out = tmp_path / f"r{follow}.json"
        main(EvalConfig(tiny_dataset, out, agent="forward", predictor=predictor, episodes=2, threads=1, waypoint_follower=follow))
        runs[follow] = json.loads(out.read_text())
    assert runs[True]["config"]["waypoint_follower"] is True and runs[False]["config"]["waypoint_follower"] is False
    # the follower turns in steps of 15 degrees, so its paths differ from the straight moves'
    assert [r["trajectory_length"] for r in runs[True]["episodes"]] != [r["trajectory_length"] for r in runs[False]["episodes"]]


def test_data_replay_is_eval_s_replay_and_prints_strict_json(tiny_dataset, monkeypatch, capsys, tmp_path):
    import tinav.metrics

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(tinav.metrics, "aggregate", lambda rows: {"navigation_error": math.inf, "success": 0.5})  # eval runs afresh
    monkeypatch.setattr(sys, "argv", ["tinav.data", "replay", str(tiny_dataset)])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        runpy.run_module("tinav.data", run_name="__main__", alter_sys=True)
    doc = json.loads(capsys.readouterr().out.strip().splitlines()[-1], parse_constant=lambda c: pytest.fail(f"{c} is not JSON"))
    assert doc["name"] == "replay" and doc["split"] == "val_unseen" and doc["NE"] is None and doc["SR"] == 0.5
    assert not list(tmp_path.iterdir())  # it writes no file


def test_stats_of_an_empty_split_and_of_a_split_without_goals(tiny_dataset, tmp_path):
    from tinav.data.stats import split_stats

    def no_goals(doc):
        for e in doc["episodes"]:
            e.pop("goals")
            e.pop("info", None)

    empty = _dataset_copy(tiny_dataset, tmp_path / "empty", lambda doc: doc.update(episodes=[]))
    goalless = _dataset_copy(tiny_dataset, tmp_path / "goalless", no_goals)
    (goalless / "val_unseen" / "val_unseen_gt.json.gz").unlink()  # no ground truth at all, as a test split
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # numpy's "mean of empty slice" included
        row = split_stats(empty, "val_unseen", check_visibility=False)
        assert row["episodes"] == 0 and all(not isinstance(v, float) or math.isfinite(v) for v in row.values())
        row = split_stats(goalless, "val_unseen", check_visibility=False)
    assert row["episodes"] == 6 and "path_length_mean" in row and "chance_success_mean" not in row


def test_a_corrupt_house_file_is_one_line_in_a_real_process(tiny_dataset, tmp_path):
    data = _dataset_copy(tiny_dataset, tmp_path / "data")
    first = _episodes(data)[0]["scene_id"]
    (data / "scenes" / f"{first}.scene.json.gz").write_bytes(b"not a house")
    out = tmp_path / "r.json"
    args = ["--data", data, "--out", out, "--agent", "replay", "--episodes", 1, "--num-envs", 1, "--threads", 1]
    env = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "tinav.eval", *map(str, args)]
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, env=env, timeout=300)
    assert_one_line(r.returncode, "\n".join(line for line in r.stderr.splitlines() if not line.startswith("[Taichi]")), first)
    assert not out.exists() and [p.name for p in tmp_path.iterdir()] == ["data"]


def test_a_bad_thread_count_in_the_environment_is_one_line(monkeypatch):
    from tinav import runtime

    monkeypatch.setattr(runtime, "_initialised_threads", None)
    for value in ("0", "two", "-1"):
        monkeypatch.setenv("TINAV_THREADS", value)
        with pytest.raises(InputError, match="TINAV_THREADS: must be an integer >= 1"):
            runtime.init_taichi()


def test_eval_writes_vlnce_s_leaderboard_predictions_and_its_long_metric_names(tiny_dataset, tmp_path):
    from tinav.data import read_split
    from tinav.eval import EvalConfig, main

    # The test split writes the predictions beside --out by default: every episode, its start and each step.
    main(EvalConfig(data=tiny_dataset, out=tmp_path / "test.json", agent="bg-cma-r2r", split="test"))
    rows = json.loads((tmp_path / "test.json").read_text())["episodes"]
    pred = json.loads((tmp_path / "test_predictions.json").read_text())
    assert set(pred) == {str(r["episode_id"]) for r in rows}
    for r in rows:
        states = pred[str(r["episode_id"])]
        assert len(states) == r["steps"] + 1 and not states[0]["stop"] and not any(s["stop"] for s in states[:-1])
        assert all(set(s) == {"position", "heading", "stop"} and len(s["position"]) == 3 for s in states)
    # On a split with goals: the replayed expert's last state is its stop, within its navigation error of the goal.
    out = tmp_path / "val.json"
    main(
        EvalConfig(
            data=tiny_dataset, out=out, agent="replay", split="val_unseen", predictions=tmp_path / "p.json", vlnce_stats=tmp_path / "s.json"
        )
    )
    goals = {e.episode_id: e.goal_position for e in read_split(tiny_dataset, "val_unseen")[0]}
    pred = json.loads((tmp_path / "p.json").read_text())
    for r in json.loads(out.read_text())["episodes"]:
        last = pred[str(r["episode_id"])][-1]
        assert last["stop"] and np.linalg.norm(np.array(last["position"]) - goals[r["episode_id"]]) <= r["navigation_error"] + 1e-6
    stats = json.loads((tmp_path / "s.json").read_text())
    assert stats["num_episodes"] == 6 and stats["success"] == 1.0 and {"distance_to_goal", "path_length", "steps_taken"} <= set(stats)


def test_eval_writes_vlnce_s_tensorboard_scalars(tiny_dataset, tmp_path):
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from tinav.eval import EvalConfig, main

    main(EvalConfig(data=tiny_dataset, out=tmp_path / "e.json", agent="replay", split="val_unseen", tensorboard=tmp_path / "tb"))
    events = EventAccumulator(str(tmp_path / "tb"))
    events.Reload()
    tags = set(events.Tags()["scalars"])
    assert {"eval_val_unseen_success", "eval_val_unseen_spl", "eval_val_unseen_path_length", "eval_val_unseen_steps_taken"} <= tags
    assert events.Scalars("eval_val_unseen_success")[0].value == 1.0
