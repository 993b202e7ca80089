"""``python -m tinav.demo`` and ``demos/house_tour.py``: headless videos, their layout, encoding and errors."""

import json
import math
import struct
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from tinav import demo
from tinav.agent.text import token_words, word_weights
from tinav.viz.panels import TextPanel, erg_panel, layout, region_size, semantic_map_panel
from tinav.viz.video import VideoOutput

REPO = Path(__file__).resolve().parents[2]
W, H = 320, 180


def run(*args, script=None):
    cmd = [sys.executable, str(script)] if script else [sys.executable, "-m", "tinav.demo"]
    return subprocess.run([*cmd, *map(str, args)], capture_output=True, text=True, cwd=REPO, timeout=300)


def read_video(path: Path) -> tuple[list[np.ndarray], str]:
    cap = cv2.VideoCapture(str(path))
    fourcc = struct.pack("<I", int(cap.get(cv2.CAP_PROP_FOURCC))).decode("ascii", "replace").lower()
    frames = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        frames.append(f[:, :, ::-1])
    cap.release()
    return frames, fourcc


@pytest.fixture(scope="module")
def expert_video(tiny_dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("video") / "expert.mp4"
    # fmt: off
    r = run("--data", tiny_dataset, "--split", "val_unseen", "--agent", "expert", "--out", out, "--fps", 10, "--max-frames", 30,
            "--size", f"{W}x{H}", "--threads", 1, "--png-every", 15)
    # fmt: on
    assert r.returncode == 0, r.stderr
    return out, r


def test_expert_video_is_30_h264_frames_with_every_panel_drawn(expert_video):
    out, r = expert_video
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    assert summary["out"] == str(out) and summary["frames"] == 30 and summary["seconds"] == 3.0
    frames, fourcc = read_video(out)
    assert len(frames) == 30
    assert frames[0].shape == (H, W, 3)
    mid = frames[15].astype(np.float64)
    regions = layout(W, H)
    assert {"rgb", "depth", "map", "text"} <= set(regions)
    for name, (x0, y0, x1, y1) in regions.items():
        assert 0 <= x0 < x1 <= W and 0 <= y0 < y1 <= H, name
        assert mid[y0:y1, x0:x1].std() > 0, f"region {name} is constant"
    assert fourcc in ("avc1", "h264"), fourcc
    import imageio_ffmpeg

    probe = subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-i", str(out)], capture_output=True, text=True)
    assert "h264" in probe.stderr.lower()
    assert not [p for p in out.parent.iterdir() if ".tmp" in p.name], "a temporary file was left behind"
    assert sorted(p.name for p in (out.parent / "expert_frames").iterdir()) == ["frame_00000.png", "frame_00015.png"]


def test_gif_and_png_frames_and_determinism(tiny_dataset, expert_video, tmp_path):
    from PIL import Image

    out = tmp_path / "clip.mp4"  # the suffix decides nothing: --gif writes a GIF
    r = run("--data", tiny_dataset, "--agent", "expert", "--out", out, "--size", f"{W}x{H}", "--max-frames", 16, "--gif", "--png-every", 15,
            "--threads", 1)  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert out.read_bytes()[:6] == b"GIF89a"
    with Image.open(out) as im:
        assert im.size == (W, H) and im.n_frames == 16
    pngs = sorted((tmp_path / "clip_frames").iterdir())
    assert [p.name for p in pngs] == ["frame_00000.png", "frame_00015.png"]
    # The same arguments give the same frames: those of the MP4 run.
    for p in pngs:
        a = cv2.imread(str(p))
        b = cv2.imread(str(expert_video[0].parent / "expert_frames" / p.name))
        assert a.shape == (H, W, 3) and np.array_equal(a, b)


@pytest.mark.parametrize(
    "case, args, message",
    [
        ("checkpoint", ["--agent", "checkpoint", "--checkpoint", "/nonexistent/ckpt.pt"], "/nonexistent/ckpt.pt: no such checkpoint file"),
        ("episode", ["--episode", "987654"], "episode 987654 is not in split val_unseen"),
        ("output", ["--out", "/nonexistent_dir/x.mp4"], "/nonexistent_dir"),
        ("size", ["--size", "321x180"], "--size 321x180"),
        ("random", ["--agent", "random", "--first-success"], "--first-success: not with --agent random"),
        ("shipped", ["--agent", "bg-cma-r2r", "--checkpoint", "x.pt"], "--checkpoint: only for --agent checkpoint"),
    ],
)
def test_one_line_errors(tiny_dataset, tmp_path, case, args, message):
    out = tmp_path / "x.mp4"
    r = run("--data", tiny_dataset, "--out", out, "--threads", 1, *args)
    assert r.returncode != 0
    assert "Traceback" not in r.stderr
    assert message in r.stderr.strip().splitlines()[-1]
    assert not out.exists() and not Path("/nonexistent_dir/x.mp4").exists()
    assert list(tmp_path.iterdir()) == []


def test_house_tour_smoke(tmp_path):
    out = tmp_path / "tour.mp4"
    tour = REPO / "demos" / "house_tour.py"
    r = run("--seed", 1, "--out", out, "--size", f"{W}x{H}", "--fps", 10, "--seconds", 1.5, "--threads", 1, script=tour)
    assert r.returncode == 0, r.stderr
    frames, fourcc = read_video(out)
    assert len(frames) == 15 and frames[0].shape == (H, W, 3) and fourcc in ("avc1", "h264")
    assert json.loads(r.stdout.strip().splitlines()[-1])["frames"] == 15


# ---------------------------------------------------------------------------------------------
# In-process pieces (no rendering)
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("size", [(320, 180), (1280, 720), (640, 640), (128, 72)])
@pytest.mark.parametrize("erg", [False, True])
def test_layout_regions_are_inside_and_disjoint(size, erg):
    w, h = size
    regions = layout(w, h, erg)
    assert ("erg" in regions) == erg
    mask = np.zeros((h, w), int)
    for x0, y0, x1, y1 in regions.values():
        assert 0 <= x0 < x1 <= w and 0 <= y0 < y1 <= h
        mask[y0:y1, x0:x1] += 1
    assert mask.max() == 1
    assert region_size(regions["rgb"]) == region_size(regions["depth"])


def test_parse_size():
    assert demo.parse_size("1280x720") == (1280, 720)
    for bad in ["1280", "12x8", "1281x720", "1280x721", "axb"]:
        with pytest.raises(SystemExit):
            demo.parse_size(bad)


def test_video_output_falls_back_to_opencv_and_is_atomic(tmp_path, monkeypatch, capsys):
    import imageio_ffmpeg

    def broken(*a, **k):
        raise RuntimeError("no ffmpeg here")

    monkeypatch.setattr(imageio_ffmpeg, "write_frames", broken)
    out = tmp_path / "fallback.mp4"
    frame = np.zeros((72, 128, 3), np.uint8)
    with VideoOutput(out, (128, 72), 10) as v:
        for k in range(3):
            frame[:, :] = 40 * k
            v.write(frame)
        assert not out.exists()  # written to a temporary file until closed
    assert v.encoder == "mp4v" and out.is_file()
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    assert len(read_video(out)[0]) == 3
    failed = tmp_path / "failed.mp4"
    with pytest.raises(KeyError):
        with VideoOutput(failed, (128, 72), 10) as v:
            v.write(frame)
            raise KeyError("boom")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fallback.mp4"]


def test_snapshot_places_waypoints_in_the_world_frame():
    from tinav.agent.candidates import Candidates

    # Heading 0 looks along -z; a waypoint 90 degrees to the left at 2 m lies at -x.
    mask = np.array([[True, True, False]])
    cands = Candidates(np.array([[0.0, math.pi / 2, 0.0]]), np.array([[1.0, 2.0, 0.0]]), np.zeros((1, 3), int), mask)
    snap = demo.snapshot({"candidates": cands, "choice": np.array([1])}, np.array([5.0, 0.0, 5.0]), 0.0)
    np.testing.assert_allclose(snap["waypoints"], [[5.0, 0.0, 4.0], [3.0, 0.0, 5.0]], atol=1e-9)
    assert snap["chosen"] == 1 and not snap["stop"]
    assert demo.snapshot({"candidates": cands, "choice": np.array([3])}, np.zeros(3), 0.0)["stop"]


def test_token_words_and_panels_draw():
    text = "Walk past the sofa and stop at the door."
    tw = token_words(text, 18)  # no tokenizer: spread proportionally over 9 words
    assert tw[0] == 0 and tw[-1] == 8 and np.all(np.diff(tw) >= 0)
    weights = word_weights(np.linspace(0, 1, 18), tw, 9)
    assert weights.shape == (9,) and weights.argmax() == 8
    panel = TextPanel(300, 120, "header", text, 360)
    img = panel.draw(weights, "step 3", ["SUCCESS", "SR 1", "SPL 1.00"])
    assert img.shape == (120, 300, 3) and img.std() > 0
    strip = erg_panel(200, 80, ["sofa", "door", "bed"], np.array([[0.2, 0.7, 0.1]]), 360)
    assert strip.shape == (80, 200, 3) and strip.std() > 0


def test_semantic_map_panel_draws_cells_heading_up_and_the_agent():
    from tinav.viz.colors import CHOSEN, PANEL, map_labels_to_rgb

    labels = np.zeros((20, 20), np.int64)
    labels[0, 0] = 3 + 7  # a category, far ahead on the left
    labels[19, :] = 1  # floor behind
    img = semantic_map_panel(240, 200, labels, 360)
    assert img.shape == (200, 240, 3)
    # 20 cells of 8 px (the largest multiple of 20 that fits under the title), centred.
    colours = {tuple(c) for c in img.reshape(-1, 3)}
    assert tuple(map_labels_to_rgb(labels)[0, 0]) in colours and tuple(map_labels_to_rgb(labels)[19, 0]) in colours
    assert tuple(PANEL) in colours
    # The cells: the category's block at the top-left corner, the floor's row at the bottom; the agent at the centre.
    cat_y, cat_x = np.nonzero((img == map_labels_to_rgb(labels)[0, 0]).all(-1))
    floor_y, floor_x = np.nonzero((img == map_labels_to_rgb(labels)[19, 0]).all(-1))
    assert cat_x.min() == floor_x.min() and cat_y.min() < floor_y.min()
    assert cat_x.max() - cat_x.min() + 1 == (floor_x.max() - floor_x.min() + 1) // 20  # one cell of twenty
    me_y, me_x = np.nonzero((img == CHOSEN).all(-1))
    assert abs(me_x.mean() - (floor_x.min() + floor_x.max()) / 2) < 2
    assert abs(me_y.mean() - (cat_y.min() + floor_y.max()) / 2) < 4
    # The snapshot of a SASRA decision carries its map, and a frame with it draws the map strip.
    snap = demo.snapshot({"attention": {}, "semmap": labels[None]}, np.zeros(3), 0.0)
    assert np.array_equal(snap["semmap"], labels)


class _FakeState:
    def __init__(self):
        self.position = np.array([[1.0, 0.0, 1.0]])
        self.heading = np.array([0.0])
        self.path = [[self.position[0].copy()]]
        self.steps = np.zeros(1, int)
        self.distance = np.array([5.0])


class _FakeWaypointEnv:
    """A decision turns 90 degrees left and walks 4 steps of 0.25 m, then STOP."""

    def __init__(self):
        self.state = _FakeState()

    def privileged(self):
        c = self.state
        return SimpleNamespace(
            position=c.position.copy(),
            heading=c.heading.copy(),
            path=tuple(tuple(p) for p in c.path),
            steps=c.steps.copy(),
            distance=c.distance.copy(),
            field=(None,),
        )

    def reset(self, seed, options):
        return {}, {}

    def step(self, action):
        c = self.state
        if action == "stop":
            return {}, 0.0, np.array([True]), np.array([False]), {"success": np.array([1.0])}
        c.heading[0] += math.pi / 2
        for _ in range(4):
            c.position[0] += 0.25 * np.array([-math.sin(c.heading[0]), 0.0, -math.cos(c.heading[0])])
            c.path[0].append(c.position[0].copy())
        c.steps[0] += 1
        return {}, 0.0, np.array([False]), np.array([False]), {}


class _FakeActor:
    def __init__(self):
        self.n, self.last = 0, {}

    def act(self, env, obs, info, fresh):
        self.n += 1
        return "go" if self.n == 1 else "stop"


def test_episode_moments_interpolate_turns_and_steps():
    moments = list(demo.episode_moments(_FakeWaypointEnv(), _FakeActor(), 1, 0, waypoint=True))
    # start, 5 turn frames (90 degrees at 15 per frame, the 6th is the first step), 4 steps, the final one.
    assert len(moments) == 1 + 5 + 4 + 1
    heads = [m.heading for m in moments]
    assert np.all(np.diff(heads[:7]) <= math.radians(15) + 1e-9) and math.isclose(heads[6], math.pi / 2)
    assert [len(m.trajectory) for m in moments[6:10]] == [2, 3, 4, 5]
    assert moments[-1].metrics["success"] == 1.0 and moments[-1].metrics["stopped"] == 1.0


class _EpisodeEnv(_FakeWaypointEnv):
    """Each episode is one decision then STOP; only the episodes in ``good`` succeed."""

    def __init__(self, good):
        super().__init__()
        self.good, self.played = set(good), []

    def reset(self, seed, options):
        self.state = _FakeState()  # a fresh start per episode
        self.played.append(options["episode_id"])
        self.current = options["episode_id"]
        return {}, {}

    def step(self, action):
        obs, r, term, trunc, info = super().step(action)
        if term[0]:
            info = {"success": np.array([float(self.current in self.good)])}
        return obs, r, term, trunc, info


class _Ep:
    def __init__(self, i):
        self.episode_id = i


class _StopActor:
    def __init__(self):
        self.last = {}

    def act(self, env, obs, info, fresh):
        return "go" if fresh[0] else "stop"


def test_first_success_plays_in_order_and_stops_at_the_first_completed_episode():
    env = _EpisodeEnv(good={7, 9})
    ep, tried, metrics = demo.first_success(env, _StopActor(), [_Ep(3), _Ep(5), _Ep(7), _Ep(9)], 0, True, False)
    assert (ep.episode_id, tried, metrics["success"]) == (7, 3, 1.0)
    assert env.played == [3, 5, 7]
    with pytest.raises(SystemExit, match="completes none of the 2 episodes"):
        demo.first_success(_EpisodeEnv(good=set()), _StopActor(), [_Ep(1), _Ep(2)], 0, True, False)
