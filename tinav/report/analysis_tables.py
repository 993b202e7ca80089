"""The Markdown of ``python -m tinav.analysis``'s documents: compare, attention and grounding files, and curves."""

from __future__ import annotations

import fnmatch
from pathlib import Path

import numpy as np

from tinav.io import markdown_table
from tinav.report.results import json_documents

COMPARE_KEYS = ("split", "episodes", "base", "other", "delta_SR", "delta_SPL", "delta_SR_95", "paired", "seeds")
PAIRED_KEYS = ("only_base", "only_other", "seed_pairs", "seeds", "sign_test_p")
ATTENTION_KEYS = ("name", "split", "episodes", "decisions", "decisions_with_a_named_detected_category", "named_share_text_keyed")
ATTENTION_KEYS += ("named_share_h_keyed", "named_share_if_uniform", "mass_on_detected_text_keyed", "detected_share_of_categories")
ATTENTION_KEYS += ("entropy_text_keyed", "most_attended", "word_decisions", "word_entropy", "word_peak")


def pct(x) -> str:
    return "–" if x is None or not np.isfinite(x) else f"{100 * x:.1f}"


def fixed(x, digits: int) -> str:
    return "–" if x is None or not np.isfinite(x) else f"{x:.{digits}f}"


def span(v) -> str:
    return f"[{v[0]:+.1f}, {v[1]:+.1f}]" if v else "–"


def render(folder: Path, files: tuple[str, ...] = ()) -> str:
    """The Markdown of every analysis file under ``folder`` (only those matching a glob of ``files``, if any)."""
    docs = json_documents(folder, lambda doc: doc.get("kind") in ("compare", "attention", "grounding"))
    if files:
        docs = [(p, d) for p, d in docs if any(fnmatch.fnmatch(p.relative_to(folder).as_posix(), g) for g in files)]
    grounding_docs = [(p, d) for p, d in docs if d["kind"] == "grounding"]
    docs = [(p, d) for p, d in docs if d["kind"] != "grounding"]
    for path, doc in docs:
        need = COMPARE_KEYS if doc["kind"] == "compare" else ATTENTION_KEYS
        missing = [k for k in need if k not in doc] + [f"paired.{k}" for k in PAIRED_KEYS if k not in doc.get("paired", PAIRED_KEYS)]
        if missing:
            raise SystemExit(
                f"{path}: field {missing[0]!r} missing from this {doc['kind']} file (rewrite it with python -m tinav.analysis)"
            )
    if not docs and not grounding_docs and files:
        raise SystemExit(f"--files {' '.join(files)}: no analysis JSON file under {folder} matches")
    if not docs and not grounding_docs:
        raise SystemExit(f"{folder}: no analysis JSON files (write them with python -m tinav.analysis compare/attention --out)")
    lines = [line for p, d in grounding_docs for line in render_grounding(p, d)]
    comps = [(p, d) for p, d in docs if d["kind"] == "compare"]
    if comps:
        header = ["comparison", "ΔSR", "95 %", "ΔSR 95 % (episodes only)", "ΔSPL", "SPL 95 %", "episodes only base succeeds on"]
        header += ["only other", "sign test p", "paths won: base, other", "p (paths)", "file"]
        rows = []
        for p, d in comps:
            pr = d["paired"]
            after = f" after the first {d['skipped_first']}" if d.get("skipped_first") else ""
            paths = d.get("paired_paths") or {}
            name = (
                f"{d['other']} − {d['base']} ({d['split']}, {d['episodes']} episodes{after}; seeds {pr['seeds'][1]} vs {pr['seeds'][0]}, "
                f"{pr['seed_pairs']} paired)"
            )
            rows.append(
                [
                    name,
                    f"{d['delta_SR']:+.1f}",
                    f"{span(d.get('delta_SR_95'))} ({d.get('interval_by', 'episodes')})",
                    span(d.get("delta_SR_95_episodes")),
                    f"{d['delta_SPL']:+.1f}",
                    span(d.get("delta_SPL_95")),
                    pr["only_base"],
                    pr["only_other"],
                    f"{pr['sign_test_p']:.2g}",
                    f"{paths.get('only_base', '–')}, {paths.get('only_other', '–')}",
                    fixed(paths.get("sign_test_p"), 3),
                    f"`{p}`",
                ]
            )
        lines += markdown_table(header, rows)
        lines.append("")
        # One row per eval file, grouped by split, then by agent and seed.
        per_seed = {}
        for _, d in comps:
            for name, profiles in d["seeds"].items():
                for s in profiles:
                    cells = [pct(s["SR"]), pct(s["OSR"]), pct(s["near_goal_but_failed"]), f"{s['TL']:.2f}"]
                    cells += [f"{pct(s['hit_cap'])} (cap {s['step_cap']})", pct(s["same_trajectory_for_all_instructions"])]
                    label = f"{name} (seed {s['train_seed']}, {d['split']})"
                    per_seed.setdefault(s["file"], ((d["split"], name, s["train_seed"]), [label, *cells]))
        header = ["agent (seed)", "SR", "OSR", "near goal, failed", "TL", "hit the step cap", "same trajectory for all instructions"]
        lines += markdown_table(header, [row for _, row in sorted(per_seed.values(), key=lambda kv: tuple(str(k) for k in kv[0]))])
        lines.append("")
    atts = [(p, d) for p, d in docs if d["kind"] == "attention"]
    if atts:
        header = ["agent", "SR (these episodes)", "decisions", "words: entropy / log L", "words: peak (× uniform)", "file"]
        rows = []
        for p, d in atts:
            cells = [pct(d.get("SR")), str(d["word_decisions"]), fixed(d["word_entropy"], 3), fixed(d["word_peak"], 2)]
            rows.append([f"{d['name']} ({d['split']}, {d['episodes']} episodes)", *cells, f"`{p}`"])
        lines += markdown_table(header, rows)
        lines.append("")
        header = ["agent", "decisions (with a named object in view)", "Ô on named objects", "Ō on named objects", "if uniform"]
        header += ["Ô selectivity", "Ô on detected", "detected share of U", "Ô entropy / log U", "Ô scores' spread"]
        header += ["rows of O: detected, undetected", "E: diagonal, off-diagonal std", "most attended", "file"]
        rows = []
        for p, d in atts:
            if not d["decisions"]:
                continue
            top = ", ".join(f"{c} ({n})" for c, n in d["most_attended"][:5])
            cells = [f"{d['decisions']} ({d['decisions_with_a_named_detected_category']})"]
            cells += [pct(d[k]) for k in ("named_share_text_keyed", "named_share_h_keyed", "named_share_if_uniform")]
            cells.append(fixed(d["named_share_text_keyed"] / d["named_share_if_uniform"], 2) if d["named_share_if_uniform"] else "–")
            cells += [pct(d["mass_on_detected_text_keyed"]), pct(d["detected_share_of_categories"]), fixed(d["entropy_text_keyed"], 3)]
            # Files written before these were measured have a dash.
            rows_of_o = f"{fixed(d.get('o_norm_detected'), 2)}, {fixed(d.get('o_norm_undetected'), 2)}"
            adjacency = f"{fixed(d.get('adjacency_diagonal_mean'), 3)}, {fixed(d.get('adjacency_off_diagonal_std'), 3)}"
            cells += [fixed(d.get("score_std_text_keyed"), 3), rows_of_o, adjacency]
            rows.append([f"{d['name']} ({d['split']}, {d['episodes']} episodes)", *cells, top, f"`{p}`"])
        lines += markdown_table(header, rows)
        lines.append("")
    return "\n".join(lines)


def render_grounding(path: Path, doc: dict) -> list[str]:
    """The Markdown of one ``grounding`` probe file: each design's selectivity, then the headroom."""
    lines = [
        f"The ERG's grounding probe (`{path}`; {doc['train_decisions']} train decisions, {doc['eval_decisions']} "
        f"{doc['eval_split']} decisions, {doc['detected_per_decision']:.1f} categories detected per decision, "
        f"{doc['steps']} updates of {doc['batch']} decision pairs each):",
        "",
    ]
    rows = []
    for name, probe in doc["probes"].items():
        b, a = probe["before_training"], probe["after_training"]
        cells = [fixed(b["selectivity"], 2), fixed(a["selectivity"], 2), pct(a["named_share"]), pct(a["named_share_if_uniform"])]
        cells += [str(a["decisions_with_a_named_detected_category"]), fixed(probe["last_loss"], 3)]
        rows.append([name, *cells])
    header = ["design", "selectivity at init", "selectivity trained", "named share trained", "if uniform"]
    lines += markdown_table([*header, "decisions with a named object", "last loss"], rows)
    h = doc["headroom"]
    lines += [
        "",
        f"Headroom on the expert's {h['moving_decisions']} moving {h['split']} decisions: a named category is in the expert's "
        f"candidate view at {pct(h['named_in_expert_view'])} %, in another candidate's view at {pct(h['named_in_another_view'])} %, "
        f"and singles out the expert's view (in it, in no other) at {pct(h['named_singles_out_expert_view'])} %. A linear probe on the "
        f"frozen RGB CNN's features of a view tells whether a category is in it with a mean ROC AUC of "
        f"{fixed(h['rgb_probe_mean_auc'], 3)} over {h['rgb_probe_categories']} categories ({fixed(h['rgb_probe_mean_auc_named'], 3)} "
        f"over those the instructions name; {h['rgb_probe_views']} views).",
        "",
    ]
    return lines


def render_curves(doc: dict) -> str:
    """The README table of a ``curves`` document (SR and SPL in %)."""
    rows = []
    for path, c in doc["runs"].items():
        lo, hi = c["last_third_range"]
        cells = [
            str(c["epochs"]),
            f"{c['select_split']} ({c['select_episodes']})",
            f"{c['best_epoch']}, {pct(c['best_SR'])}, {pct(c['best_SPL'])}",
            f"epochs {c['last_third_epochs'][0]}-{c['last_third_epochs'][1]}",
            pct(c["last_third_max_move"]),
            f"{pct(lo)}-{pct(hi)}",
            pct(c["last_third_mean_SR"]),
            f"{c['wall_hours']:.2f}",
        ]
        rows.append([f"`{path}`", *cells])
    header = ["run (log)", "epochs", "selection", "best.pt: epoch, SR, SPL", "last third", "largest move between epochs", "range"]
    return "\n".join(markdown_table([*header, "mean SR", "hours"], rows))
