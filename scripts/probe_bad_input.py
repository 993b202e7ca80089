"""Try tinav as a new user would, with bad input, and record what each command does.

    python scripts/probe_bad_input.py [--out results/robustness/probes.json]

It generates a tiny dataset and trains a quick BG-CMA checkpoint in a temporary folder, then
corrupts copies of them (a checkpoint that pickles ``os.system``, NaN weights, flipped bits, a goal
inside furniture, a start 50 m up, an episode without goals, an empty instruction, a folder without
its marker, a truncated house, a broken split) and runs the real command lines on them, on bad
flags and output paths, under a full disk (a file-size limit) and with Ctrl-C. For every probe it
records the exit status, the stderr lines, whether a traceback was printed and whether any file
appeared that should not have (a stray ``.tmp``, a half-written output). A probe passes when the
command exits non-zero with exactly one ``error: ...`` line naming what it should name and no
traceback or stray file, or, where the input is valid, does the right thing. It exits 1 if any
probe fails. About 5 minutes on 2 cores.
"""

from __future__ import annotations

import argparse
import gzip
import json
import os
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "TINAV_THREADS": "1", "OMP_NUM_THREADS": "1", "HF_HUB_OFFLINE": "1"}


def run(*argv: str, cwd: Path, fsize: int | None = None) -> subprocess.CompletedProcess:
    """Run ``python -m argv``; with ``fsize``, under that file-size limit in bytes (a full disk, as ``ulimit -f``)."""

    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (fsize, fsize))

    return subprocess.run(
        [sys.executable, "-m", *argv], cwd=cwd, env=ENV, capture_output=True, text=True, timeout=900, preexec_fn=limit if fsize else None
    )


def ctrl_c_probe(work: Path, data: str) -> dict:
    """Ctrl-C during a quick run's second epoch: one line naming ``last.pt`` and the command that resumes it, exit 130."""
    out = work / "interrupted_run"
    argv = ["tinav.train", "--data", data, "--out", str(out), "--preset", "quick", "--epochs", "3", "--threads", "1"]
    t = time.time()
    # A shell starts a background job with SIGINT ignored, and Python then keeps ignoring it: restore the default first.
    proc = subprocess.Popen(
        [sys.executable, "-m", *argv],
        cwd=work,
        env=ENV,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    while not (out / "last.pt").exists() and proc.poll() is None and time.time() - t < 600:
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=600)
    lines = [x for x in err.replace("\r", "\n").splitlines() if x.startswith(("interrupted", "error", "Traceback", "KeyboardInterrupt"))]
    line = lines[0] if lines else ""
    ok = proc.returncode == 130 and len(lines) == 1 and line.startswith(f"interrupted: {out / 'last.pt'}") and line.endswith(" --resume")
    stray = sorted(p.name for p in out.glob("*tmp*"))
    return {
        "probe": "Ctrl-C during training",
        "command": "python -m " + " ".join(a.replace(str(work), "$WORK") for a in argv) + "  (SIGINT after the first epoch)",
        "exit": proc.returncode,
        "error_line": line.replace(str(work), "$WORK")[:300],
        "stderr_lines": len([x for x in err.splitlines() if x.strip()]),
        "traceback": "Traceback" in err,
        "stray_files": stray,
        "seconds": round(time.time() - t, 1),
        "pass": bool(ok and "Traceback" not in err and not stray),
    }


def files(folder: Path) -> set[str]:
    return {str(p.relative_to(folder)) for p in folder.rglob("*")}


def edit_split(data: Path, split: str, change) -> None:
    """Rewrite ``{split}.json.gz`` of ``data`` with ``change(doc)`` applied."""
    path = data / split / f"{split}.json.gz"
    doc = json.loads(gzip.decompress(path.read_bytes()))
    change(doc)
    path.write_bytes(gzip.compress(json.dumps(doc).encode()))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "robustness" / "probes.json")
    args = ap.parse_args()
    t0 = time.time()
    work = Path(tempfile.mkdtemp(prefix="tinav-probes-"))
    rows = []
    try:
        data = work / "tiny"
        r = run("tinav.data", "generate", "--out", str(data), "--preset", "tiny", "--workers", "1", cwd=work)
        assert r.returncode == 0, r.stderr
        r = run(
            "tinav.train",
            "--model",
            "bg-cma",
            "--data",
            str(data),
            "--out",
            str(work / "run"),
            "--preset",
            "quick",
            "--threads",
            "1",
            cwd=work,
        )
        assert r.returncode == 0, r.stderr
        ckpt = work / "run" / "last.pt"

        def copy(name: str) -> Path:
            dst = work / name
            shutil.copytree(data, dst)
            return dst

        # ---- corrupted inputs -----------------------------------------------------------------
        import pickle

        import torch

        class Evil:
            def __reduce__(self):
                return (os.system, (f"touch {work / 'PWNED'}",))

        (work / "evil.pt").write_bytes(pickle.dumps({"agent": Evil()}))
        sd = torch.load(ckpt, map_location="cpu", weights_only=True)
        module = next(iter(sd["agent"].values()))  # {module name: state dict}
        key = next(k for k, v in module.items() if torch.is_floating_point(v))
        module[key] = torch.full_like(module[key], float("nan"))
        from tinav.agent.checkpoint import tensor_checksum

        sd["checksum"] = tensor_checksum(sd["agent"], sd.get("optimizer"))  # as a run that diverged would write it
        torch.save(sd, work / "nan.pt")

        from tinav.data import SceneStore, read_split

        eps, _ = read_split(data, "val_unseen")
        scene = SceneStore(data / "scenes").get(eps[0].scene_id)
        big = max((o for o in scene.objects if o.box.is_obstacle() and o.category != "door"), key=lambda o: o.box.hx * o.box.hz)
        bad_goal = copy("bad_goal")
        edit_split(bad_goal, "val_unseen", lambda d: d["episodes"][-1]["goals"][0].update(position=[big.box.cx, 0.0, big.box.cz]))
        bad_goal_id = eps[-1].episode_id
        high = copy("high_start")
        edit_split(
            high, "val_unseen", lambda d: d["episodes"][0].update(start_position=[eps[0].start_position[0], 50.0, eps[0].start_position[2]])
        )
        no_marker = copy("no_marker")
        (no_marker / "tinav_dataset.json").unlink()
        truncated = copy("truncated")
        house = truncated / "scenes" / f"{eps[0].scene_id}.scene.json.gz"
        house.write_bytes(house.read_bytes()[:200])
        broken = copy("broken")
        (broken / "train" / "train.json.gz").write_bytes(b"not gzip")
        empty = copy("empty")
        edit_split(empty, "val_unseen", lambda d: d.update(episodes=[]))
        goalless = copy("goalless")
        edit_split(goalless, "val_unseen", lambda d: [e.pop("goals", None) for e in d["episodes"]])
        (goalless / "val_unseen" / "val_unseen_gt.json.gz").unlink()  # a test-like split: no ground truth at all
        one_goalless = copy("one_goalless")  # the trust issue: one val episode without goals, beside its ground truth
        edit_split(one_goalless, "val_unseen", lambda d: d["episodes"][-1].pop("goals"))
        mute = copy("mute")
        edit_split(mute, "val_unseen", lambda d: d["episodes"][0]["instruction"].update(instruction_text="   "))
        ck = torch.load(ckpt, map_location="cpu", weights_only=True)  # about 3,000 flipped exponent bits, checksum kept
        weights = max((v for m in ck["agent"].values() for v in m.values() if v.dtype == torch.float32), key=torch.numel)
        bits = weights.view(-1).view(torch.int32)
        bits[: min(3000, bits.numel())] ^= 1 << 30
        torch.save(ck, work / "flipped.pt")
        # Ctrl-C first: the run it leaves after one epoch of three is then resumed under a file-size limit.
        rows.append(ctrl_c_probe(work, str(data)))
        print(("PASS " if rows[-1]["pass"] else "FAIL ") + rows[-1]["probe"] + " | " + rows[-1]["error_line"], flush=True)
        full = work / "full_disk_run"
        shutil.copytree(work / "interrupted_run", full)
        fsize = (full / "last.pt").stat().st_size // 2
        existing = copy("existing")
        (work / "a_file").write_text("x")
        (work / "outdir").mkdir()

        D, V = str(data), ["--split", "val_unseen"]
        ev = ["tinav.eval", "--agent", "replay"]
        probes = [
            # (name, argv, expect: "error" + words the line must hold | "ok", files allowed to appear)
            (
                "checkpoint that pickles os.system",
                ["tinav.eval", "--checkpoint", str(work / "evil.pt"), "--data", D, "--out", "e.json"],
                ("error", "evil.pt"),
            ),
            (
                "checkpoint with NaN weights",
                ["tinav.eval", "--checkpoint", str(work / "nan.pt"), "--data", D, "--out", "e.json"],
                ("error", "NaN"),
            ),
            (
                "goal inside furniture (eval)",
                [*ev, "--data", str(bad_goal), "--out", "e.json", *V],
                ("error", f"episode {bad_goal_id}", "goals"),
            ),
            ("goal inside furniture (data replay)", ["tinav.data", "replay", str(bad_goal), *V], ("error", f"episode {bad_goal_id}")),
            ("start 50 m above the floor", [*ev, "--data", str(high), "--out", "e.json", *V], ("error", "start_position", "floor")),
            (
                "folder without its marker (stats)",
                ["tinav.data", "stats", str(no_marker), "--no-visibility"],
                ("error", "tinav_dataset.json"),
            ),
            (
                "folder without its marker (train)",
                ["tinav.train", "--data", str(no_marker), "--out", "r", "--preset", "quick"],
                ("error", "tinav_dataset.json"),
            ),
            ("truncated house file", [*ev, "--data", str(truncated), "--out", "e.json", *V], ("error", "scene")),
            (
                "split that is not gzip (train)",
                ["tinav.train", "--data", str(broken), "--out", "r", "--preset", "quick"],
                ("error", "train.json.gz"),
            ),
            ("stats on an empty split", ["tinav.data", "stats", str(empty), "--no-visibility"], ("ok",)),
            ("stats on a split without goals", ["tinav.data", "stats", str(goalless), "--no-visibility"], ("ok",)),
            (
                "generate into a non-empty folder",
                ["tinav.data", "generate", "--out", str(existing), "--preset", "tiny"],
                ("error", "--force"),
            ),
            ("generate --seed -5", ["tinav.data", "generate", "--out", "g", "--preset", "tiny", "--seed", "-5"], ("error", "--seed", "-5")),
            (
                "generate --workers 0",
                ["tinav.data", "generate", "--out", "g", "--preset", "tiny", "--workers", "0"],
                ("error", "--workers"),
            ),
            ("train --threads 0", ["tinav.train", "--data", D, "--out", "r", "--threads", "0"], ("error", "--threads")),
            (
                "train --max-candidates 0",
                ["tinav.train", "--data", D, "--out", "r", "--max-candidates", "0"],
                ("error", "--max-candidates"),
            ),
            ("train --lr -1", ["tinav.train", "--data", D, "--out", "r", "--lr", "-1"], ("error", "--lr")),
            ("train --out is a file", ["tinav.train", "--data", D, "--out", str(work / "a_file"), "--preset", "quick"], ("error", "--out")),
            ("eval --episodes 0", [*ev, "--data", D, "--out", "e.json", "--episodes", "0"], ("error", "--episodes")),
            ("eval --episodes -1", [*ev, "--data", D, "--out", "e.json", "--episodes", "-1"], ("error", "--episodes")),
            ("eval --out is a folder", [*ev, "--data", D, "--out", str(work / "outdir"), *V], ("error", "--out")),
            ("eval --out under a file", [*ev, "--data", D, "--out", str(work / "a_file" / "e.json"), *V], ("error", "--out")),
            ("demo --size 100000x100000", ["tinav.demo", "--data", D, "--out", "d.mp4", "--size", "100000x100000"], ("error", "--size")),
            ("demo into a missing folder", ["tinav.demo", "--data", D, "--out", str(work / "nowhere" / "d.mp4")], ("error", "--out")),
            ("a valid replay still works", ["tinav.data", "replay", D, *V], ("ok",)),
            # The trust issue (43), items 7-11.
            *(
                (f"a val episode without goals ({what})", argv, ("error", f"episode {eps[-1].episode_id}", "goals"))
                for what, argv in (
                    ("eval", [*ev, "--data", str(one_goalless), "--out", "e.json", *V]),
                    ("data replay", ["tinav.data", "replay", str(one_goalless), *V]),
                    ("stats", ["tinav.data", "stats", str(one_goalless), "--no-visibility"]),
                    ("demo", ["tinav.demo", "--data", str(one_goalless), "--out", "d.mp4", *V]),
                )
            ),
            (
                "an empty instruction",
                [*ev, "--data", str(mute), "--out", "e.json", *V],
                ("error", f"episode {eps[0].episode_id}", "instruction_text"),
            ),
            (
                "a checkpoint with 3,000 flipped exponent bits",
                ["tinav.eval", "--checkpoint", str(work / "flipped.pt"), "--data", D, "--out", "e.json"],
                ("error", "flipped.pt", "checksum"),
            ),
            (
                "train --predictor that is not a checkpoint (no --out left behind)",
                ["tinav.train", "--data", D, "--out", "r", "--preset", "quick", "--predictor", str(work / "a_file")],
                ("error", "a_file"),
            ),
            (
                "train whose checkpoint write fails (file too large)",
                ["tinav.train", "--data", D, "--out", str(full), "--preset", "quick", "--epochs", "3", "--threads", "1", "--resume"],
                ("error", str(full), ".pt", "could not be written"),
                {"fsize": fsize, "writes": full},
            ),
        ]
        for name, argv, expect, *opts in probes:
            opt = opts[0] if opts else {}
            cwd = work / "cwd"
            cwd.mkdir(exist_ok=True)
            before = files(work)
            kept = {p: p.read_bytes() for p in opt["writes"].glob("*.pt")} if "writes" in opt else {}
            t = time.time()
            r = run(*argv, cwd=cwd, fsize=opt.get("fsize"))
            appeared = sorted(files(work) - before)  # none of these probes may write a file
            if "writes" in opt:  # a run folder may grow, but never by a temporary file, and its checkpoints stay as they were
                appeared = [a for a in appeared if "tmp" in a] + [str(p) for p, b in kept.items() if p.read_bytes() != b]
            err = [line for line in r.stderr.splitlines() if line.strip()]
            last = err[-1] if err else ""
            errors = [line for line in err if line.startswith("error: ")]
            if expect[0] == "error":
                ok = r.returncode == 2 and len(errors) == 1 and all(w in errors[0] for w in expect[1:]) and "Traceback" not in r.stderr
            else:
                ok = r.returncode == 0 and "Traceback" not in r.stderr and "Warning" not in r.stderr
            ok = ok and not appeared and not (work / "PWNED").exists()
            rows.append(
                {
                    "probe": name,
                    "command": "python -m " + " ".join(a.replace(str(work), "$WORK") for a in argv),
                    "exit": r.returncode,
                    "error_line": (errors[0] if errors else last).replace(str(work), "$WORK")[:300],
                    "stderr_lines": len(err),
                    "traceback": "Traceback" in r.stderr,
                    "stray_files": appeared,
                    "seconds": round(time.time() - t, 1),
                    "pass": bool(ok),
                }
            )
            print(("PASS " if ok else "FAIL ") + name + " | " + rows[-1]["error_line"], flush=True)
            shutil.rmtree(cwd, ignore_errors=True)
        rows.append({"probe": "the pickled os.system never ran", "pass": not (work / "PWNED").exists()})
    finally:
        shutil.rmtree(work, ignore_errors=True)
    doc = {"probes": rows, "passed": sum(r["pass"] for r in rows), "total": len(rows), "seconds": round(time.time() - t0)}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_name(f".{args.out.name}.tmp")
    tmp.write_text(json.dumps(doc, indent=1) + "\n")
    os.replace(tmp, args.out)
    print(f"{doc['passed']}/{doc['total']} probes pass ({doc['seconds']} s): {args.out}")
    return 0 if doc["passed"] == doc["total"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
