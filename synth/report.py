"""`synth report RUN_DIR`: RUN_DIR/report.html and RUN_DIR/report.md with pictures in RUN_DIR/report/.

Everything is read from the run directory written by `synth generate` (config.json, summary.json,
manifest.jsonl, sequences/<id>/{motion.npz, meta.json, rgb/, contact/}); the metrics come from
synth.evaluate (RUN_DIR/eval.json is reused when it is newer than the manifest, otherwise the run
is evaluated and eval.json rewritten). Both documents reference the same PNG files by relative
path, so the folder can be copied or zipped as it is.
"""
from __future__ import annotations

import html
import json
import math
import os
import time
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from synth import manifest as _manifest
from synth.config_io import flatten
from synth.evaluate import PAPER, evaluate_run
from synth.jsonio import json_default

STAGES = ("load", "grasp", "grasp_opt", "infill", "motion_opt", "write", "usd", "render")

# per-sequence value -> (label, paper value or None); eval rows first, then generate's own checks
HIST_EVAL = [("contact", "contact (0/1)", None), ("depth_cm", "inter. depth [cm]", 0.16),
             ("volume_cm3", "inter. volume [cm^3]", 0.48), ("contact_area_cm2", "hand contact area [cm^2]", None),
             ("skating", "foot skating ratio", 0.394), ("non_collision", "non-collision", 0.9743)]
HIST_MANIFEST = [("last_penetration_cm", "last-frame penetration [cm] (generate)"),
                 ("last_feet_height_cm", "last-frame feet height [cm] (generate)"),
                 ("max_hand_step_cm", "max hand step / frame [cm] (generate)"),
                 ("min_body_z_cm", "min body z [cm] (generate)")]


# --------------------------------------------------------------------------- data
def load_eval(run_dir: Path, recompute: bool = False, volume: bool = True, log=None,
              mocap_reference: Optional[Path] = None, physics: bool = False) -> Optional[dict]:
    """The run's evaluation: eval.json when fresh, else computed (and eval.json rewritten); a
    mocap reference or physics asked for recomputes it. None when the run has no sequences at all."""
    ej, man = run_dir / "eval.json", run_dir / "manifest.jsonl"
    recompute = recompute or mocap_reference is not None or physics
    if ej.exists() and not recompute and (not man.exists() or ej.stat().st_mtime >= man.stat().st_mtime):
        try:
            return json.loads(ej.read_text())
        except json.JSONDecodeError:
            pass  # a broken eval.json is simply recomputed
    try:
        res = evaluate_run(run_dir, volume=volume, log=log, mocap_reference=mocap_reference, physics=physics)
    except FileNotFoundError:
        return None
    ej.write_text(json.dumps(res, indent=2, default=json_default))
    return res


def _read_json(p: Path) -> dict:
    try:
        return json.loads(p.read_text()) if p.exists() else {}
    except json.JSONDecodeError:
        return {}


def _records(run_dir: Path) -> list[dict]:
    recs = list(_manifest.latest(run_dir / "manifest.jsonl").values())
    if not recs:  # no manifest: every committed sequence counts as done
        for d in sorted((run_dir / "sequences").glob("*/motion.npz")):
            meta = _read_json(d.parent / "meta.json")
            recs.append({"id": d.parent.name, "status": "done", "object": meta.get("object"),
                         "group": meta.get("group"), "timings": meta.get("timings", {})})
    # failed records carry no object name: take it from a finished sequence of the same group
    by_group = {r.get("group"): r.get("object") for r in recs if r.get("object")}
    for r in recs:
        if not r.get("object"):
            r["object"] = by_group.get(r.get("group"), "?")
    return sorted(recs, key=lambda r: r["id"])


# --------------------------------------------------------------------------- figures
def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def fig_histograms(ev: Optional[dict], recs: list[dict], path: Path) -> Optional[Path]:
    rows = ev.get("per_sequence", []) if ev else []
    panels = []
    for key, label, paper in HIST_EVAL:
        vals = [float(r[key]) for r in rows if r.get(key) is not None]
        if vals:
            panels.append((label, vals, paper))
    for key, label in HIST_MANIFEST:
        vals = [float(r["metrics"][key]) for r in recs if r.get("metrics", {}).get(key) is not None]
        if vals:
            panels.append((label, vals, None))
    if not panels:
        return None
    plt = _plt()
    nc = 3
    nr = math.ceil(len(panels) / nc)
    fig, axes = plt.subplots(nr, nc, figsize=(4 * nc, 2.8 * nr), squeeze=False)
    for ax, (label, vals, paper) in zip(axes.ravel(), panels):
        ax.hist(vals, bins=min(20, max(5, len(vals))), color="#4c72b0", edgecolor="white")
        ax.axvline(float(np.mean(vals)), color="k", lw=1, label=f"ours mean {np.mean(vals):.3g}")
        if paper is not None:
            ax.axvline(paper, color="#c44e52", ls="--", lw=1.5, label=f"paper {paper:g}")
        ax.set_title(label, fontsize=10)
        ax.set_ylabel("sequences")
        ax.legend(fontsize=7)
    for ax in axes.ravel()[len(panels):]:
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def per_object_table(ev: Optional[dict], recs: list[dict]) -> list[dict]:
    success = {r["id"]: r.get("success") for r in (ev or {}).get("per_sequence", []) if r.get("id")}
    out: dict[str, dict] = {}
    for r in recs:
        o = out.setdefault(str(r.get("object")), {"object": str(r.get("object")), "total": 0, "done": 0,
                                                  "evaluated": 0, "success": 0})
        o["total"] += 1
        if r.get("status") == "done":
            o["done"] += 1
            s = success.get(r["id"])
            if s is not None:
                o["evaluated"] += 1
                o["success"] += int(bool(s))
    return sorted(out.values(), key=lambda o: o["object"])


def fig_per_object(table: list[dict], path: Path) -> Optional[Path]:
    if not table:
        return None
    plt = _plt()
    names = [o["object"] for o in table]
    x = np.arange(len(names))
    gen = [o["done"] / o["total"] for o in table]
    suc = [o["success"] / o["evaluated"] if o["evaluated"] else 0.0 for o in table]
    fig, ax = plt.subplots(figsize=(max(5, 0.6 * len(names) + 2), 3.4))
    ax.bar(x - 0.2, gen, 0.4, label="generated (done / attempted)", color="#8c8c8c")
    ax.bar(x + 0.2, suc, 0.4, label="grasp success (of evaluated)", color="#55a868")
    for i, o in enumerate(table):
        ax.text(i, 1.02, f"n={o['total']}", ha="center", fontsize=7)
    ax.set_xticks(x, names, rotation=45, ha="right", fontsize=8)
    ax.set_ylim(0, 1.12)
    ax.set_ylabel("rate")
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def fig_timings(recs: list[dict], path: Path) -> Optional[Path]:
    done = [r for r in recs if r.get("status") == "done" and r.get("timings")]
    if not done:
        return None
    stages = [s for s in STAGES if any(r["timings"].get(s) for r in done)]
    stages += sorted({k for r in done for k in r["timings"]} - set(STAGES))
    if len(done) > 40:  # one bar per object keeps the chart readable
        groups: dict[str, list] = {}
        for r in done:
            groups.setdefault(str(r.get("object")), []).append(r)
        labels = [f"{k} (n={len(v)})" for k, v in sorted(groups.items())]
        data = {s: [float(np.mean([r["timings"].get(s, 0) for r in v])) for _, v in sorted(groups.items())]
                for s in stages}
        title = "mean stage time per sequence, by object"
    else:
        labels = [r["id"] for r in done]
        data = {s: [float(r["timings"].get(s, 0)) for r in done] for s in stages}
        title = "stage time per sequence"
    labels.append("mean")
    for s in stages:
        data[s].append(float(np.mean([r["timings"].get(s, 0) for r in done])))
    plt = _plt()
    fig, ax = plt.subplots(figsize=(max(5, 0.35 * len(labels) + 3), 3.6))
    bottom = np.zeros(len(labels))
    cmap = plt.get_cmap("tab10")
    for i, s in enumerate(stages):
        v = np.asarray(data[s])
        ax.bar(np.arange(len(labels)), v, 0.7, bottom=bottom, label=s, color=cmap(i % 10))
        bottom += v
    ax.set_xticks(np.arange(len(labels)), labels, rotation=60, ha="right", fontsize=7)
    ax.set_ylabel("seconds")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=7, ncol=2, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def _equal_3d(ax, pts: np.ndarray) -> None:
    lo, hi = pts.min(0), pts.max(0)
    c, r = (lo + hi) / 2, max(float((hi - lo).max()) / 2, 1e-3)
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - r, c[2] + r)
    ax.set_box_aspect((1, 1, 1), zoom=1.25)


def fig_contact(seq_ids: list[str], motions: dict[str, dict], path: Path) -> Optional[Path]:
    """Per sequence: the object's points coloured by object_contact (two views), and the right hand at
    the last frame coloured by body_contact, with the object's points in grey."""
    seqs = [s for s in seq_ids if "object_points" in motions[s] and "object_contact" in motions[s]]
    if not seqs:
        return None
    plt = _plt()
    fig = plt.figure(figsize=(10, 3.2 * len(seqs)))
    sc = None
    for row, sid in enumerate(seqs):
        m = motions[sid]
        op = np.asarray(m["object_points"], np.float64)
        oc = np.clip(np.asarray(m["object_contact"], np.float64), 0, 1)
        for col, (elev, azim) in enumerate([(25, -60), (80, -90)]):
            ax = fig.add_subplot(len(seqs), 3, 3 * row + col + 1, projection="3d")
            sc = ax.scatter(*op.T, c=oc, cmap="viridis", vmin=0, vmax=1, s=3, depthshade=False)
            ax.view_init(elev, azim)
            _equal_3d(ax, op)
            ax.set_axis_off()
            ax.set_title(f"{sid}: object contact ({'side' if col == 0 else 'top'})", fontsize=9)
        ax = fig.add_subplot(len(seqs), 3, 3 * row + 3, projection="3d")
        bv = np.asarray(m["body_vertices"])
        last = bv[-1] if bv.ndim == 3 else bv
        ids = np.asarray(m.get("right_hand_ids", m.get("hand_vertex_ids", np.arange(0))), np.int64)
        if ids.size and "body_contact" in m:
            bc = np.asarray(m["body_contact"], np.float64)
            bc = bc[-1] if bc.ndim == 2 else bc
            hp = last[ids]
            ax.scatter(*op[::4].T, c="0.8", s=1, depthshade=False)
            ax.scatter(*hp.T, c=np.clip(bc[ids], 0, 1), cmap="viridis", vmin=0, vmax=1, s=2, depthshade=False)
            _equal_3d(ax, np.concatenate([hp, op]))
            ax.set_title("right hand, last frame: body contact", fontsize=9)
        else:
            ax.set_title("no hand ids / body_contact in motion.npz", fontsize=9)
        ax.set_axis_off()
    fig.subplots_adjust(left=0, right=0.9, bottom=0, top=0.95, wspace=0, hspace=0.05)
    if sc is not None:
        fig.colorbar(sc, cax=fig.add_axes([0.92, 0.25, 0.015, 0.5]), label="contact probability")
    fig.savefig(path, dpi=80, bbox_inches="tight")
    plt.close(fig)
    return path


def fig_turntable(contact_dir: Path, path: Path, n: int = 4) -> Optional[Path]:
    """Four views of the renderer's contact turntable (contact/<view>.png) side by side."""
    views = sorted(contact_dir.glob("*.png"))
    if not views:
        return None
    views = views[:: max(1, len(views) // n)][:n]
    plt = _plt()
    fig, axes = plt.subplots(1, len(views), figsize=(2.6 * len(views), 2.6), squeeze=False)
    for ax, v in zip(axes[0], views):
        ax.imshow(plt.imread(str(v)))
        ax.set_title(f"view {int(v.stem)}", fontsize=9)
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def _frame_indices(T: int) -> list[int]:
    return sorted({0, (T - 1) // 2, T - 1})


def fig_frames(seq_dir: Path, m: Optional[dict], cameras: tuple[str, ...], path: Path) -> Optional[Path]:
    """One sequence's frames 0, mid, last: rendered PNGs per camera when present, else a scatter of
    the (subsampled) body vertices and the object."""
    plt = _plt()
    rows = []
    for cam in cameras:
        pngs = sorted((seq_dir / "rgb" / cam).glob("*.png"))
        if pngs:
            rows.append((cam, [pngs[i] for i in _frame_indices(len(pngs))]))
    if rows:
        ncol = max(len(r[1]) for r in rows)
        fig, axes = plt.subplots(len(rows), ncol, figsize=(3.2 * ncol, 2.6 * len(rows)), squeeze=False)
        for ax_row, (cam, files) in zip(axes, rows):
            for ax, f in zip(ax_row, files):
                ax.imshow(plt.imread(str(f)))
                ax.set_title(f"{cam} frame {int(f.stem)}", fontsize=9)
            for ax in ax_row:
                ax.axis("off")
    elif m is not None and "body_vertices" in m:
        bv = np.asarray(m["body_vertices"])
        bv = bv[None] if bv.ndim == 2 else bv
        ov = np.asarray(m.get("object_vertices", np.zeros((0, 3))))
        step = max(1, bv.shape[1] // 1500)
        idx = _frame_indices(bv.shape[0])
        fig = plt.figure(figsize=(3.4 * len(idx), 3.4))
        allp = np.concatenate([bv[:, ::step].reshape(-1, 3), ov])
        for k, t in enumerate(idx):
            ax = fig.add_subplot(1, len(idx), k + 1, projection="3d")
            b = bv[t, ::step]
            ax.scatter(*b.T, s=0.5, c=b[:, 2], cmap="copper", depthshade=False)
            if len(ov):
                ax.scatter(*ov[::max(1, len(ov) // 800)].T, s=1, c="#2a9d8f", depthshade=False)
            ax.view_init(15, -70)
            _equal_3d(ax, allp)
            ax.set_title(f"frame {t} (no renders: vertex scatter)", fontsize=8)
            ax.set_axis_off()
    else:
        return None
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


# --------------------------------------------------------------------------- documents
class _Doc:
    """The report as blocks, written out both as Markdown and as HTML."""

    def __init__(self, title: str):
        self.title = title
        self.blocks: list[tuple] = []

    def h(self, text: str):
        self.blocks.append(("h", text))

    def p(self, text: str):
        self.blocks.append(("p", text))

    def table(self, header: list[str], rows: list[list]):
        self.blocks.append(("table", header, [[("" if c is None else str(c)) for c in r] for r in rows]))

    def img(self, rel: str, caption: str):
        self.blocks.append(("img", rel, caption))

    def links(self, label: str, items: list[tuple[str, str]]):
        self.blocks.append(("links", label, items))

    def pre(self, text: str):
        self.blocks.append(("pre", text))

    def markdown(self) -> str:
        out = [f"# {self.title}", ""]
        for b in self.blocks:
            if b[0] == "h":
                out += [f"## {b[1]}", ""]
            elif b[0] == "p":
                out += [b[1], ""]
            elif b[0] == "table":
                esc = lambda c: c.replace("|", "\\|").replace("\n", " ")  # noqa: E731
                out.append("| " + " | ".join(esc(c) for c in b[1]) + " |")
                out.append("|" + "---|" * len(b[1]))
                out += ["| " + " | ".join(esc(c) for c in r) + " |" for r in b[2]]
                out.append("")
            elif b[0] == "img":
                out += [f"![{b[2]}]({b[1]})", "", f"*{b[2]}*", ""]
            elif b[0] == "pre":
                out += ["```", b[1], "```", ""]
            elif b[0] == "links":
                out += [b[1] + " " + ", ".join(f"[{t}]({r})" for r, t in b[2]), ""]
        return "\n".join(out)

    def html(self) -> str:
        e = html.escape
        body = [f"<h1>{e(self.title)}</h1>"]
        for b in self.blocks:
            if b[0] == "h":
                body.append(f"<h2>{e(b[1])}</h2>")
            elif b[0] == "p":
                body.append(f"<p>{e(b[1])}</p>")
            elif b[0] == "table":
                head = "".join(f"<th>{e(c)}</th>" for c in b[1])
                rows = "".join("<tr>" + "".join(f"<td>{e(c)}</td>" for c in r) + "</tr>" for r in b[2])
                body.append(f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>")
            elif b[0] == "img":
                body.append(f'<figure><img src="{e(b[1])}" alt="{e(b[2])}"><figcaption>{e(b[2])}</figcaption></figure>')
            elif b[0] == "pre":
                body.append(f"<pre>{e(b[1])}</pre>")
            elif b[0] == "links":
                body.append(f"<p>{e(b[1])} " + ", ".join(f'<a href="{e(r)}">{e(t)}</a>' for r, t in b[2]) + "</p>")
        css = ("body{font-family:system-ui,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}"
               "table{border-collapse:collapse;margin:0.5em 0 1.5em;font-size:0.9em}"
               "th,td{border:1px solid #ccc;padding:3px 8px;text-align:left;vertical-align:top}"
               "th{background:#f2f2f2}tr:nth-child(even) td{background:#fafafa}"
               "figure{margin:1em 0}img{max-width:100%;border:1px solid #ddd}"
               "figcaption{font-size:0.85em;color:#555}pre{background:#f6f6f6;padding:0.6em;overflow-x:auto;"
               "font-size:0.8em;white-space:pre-wrap}h2{border-bottom:1px solid #ddd;padding-bottom:0.2em}")
        return (f"<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{e(self.title)}</title>"
                f"<style>{css}</style></head><body>\n" + "\n".join(body) + "\n</body></html>\n")


def _fmt(v, digits: int = 4) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "n/a"
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return f"{float(v):.{digits}g}"


def metric_rows(ev: Optional[dict]) -> list[list]:
    """Ours beside the paper's number, one row per metric of synth.evaluate.PAPER."""
    rows = []
    for key, label, paper, prow, lower in PAPER:
        v = (ev or {}).get("metrics", {}).get(key)
        note = prow
        if v is None:
            note = f"{prow}; n/a: {(ev or {}).get('not_available', {}).get(key, 'no evaluated sequence')}"
        rows.append([label, _fmt(v), "-" if paper is None else f"{paper:g}", "lower" if lower else "higher",
                     (ev or {}).get("counts", {}).get(key, 0), note])
    return rows


def build_report(run_dir, recompute: bool = False, volume: bool = True, num_sequences: int = 3,
                 cameras: tuple[str, ...] = ("third", "first"),
                 log: Optional[Callable[[str], None]] = None, mocap_reference: Optional[Path] = None,
                 physics: bool = False) -> dict:
    """Write RUN_DIR/report.html, RUN_DIR/report.md and RUN_DIR/report/*.png.

    Returns {"html": Path, "md": Path, "images": [Path], "eval": dict | None}."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise FileNotFoundError(f"{run_dir}: not a directory")
    if not (run_dir / "manifest.jsonl").exists() and not any((run_dir / "sequences").glob("*/motion.npz")):
        raise FileNotFoundError(f"{run_dir}: no manifest.jsonl and no sequences/*/motion.npz "
                                "(is it a `synth generate` run?)")
    img_dir = run_dir / "report"
    img_dir.mkdir(exist_ok=True)
    for old in [*img_dir.glob("*.png"), *img_dir.glob("*.jpg")]:  # figures of an earlier report that may not be redrawn
        old.unlink()
    ev = load_eval(run_dir, recompute=recompute, volume=volume, log=log, mocap_reference=mocap_reference,
                   physics=physics)
    recs = _records(run_dir)
    cfg = _read_json(run_dir / "config.json")
    summary = _read_json(run_dir / "summary.json")
    resolved = cfg.get("resolved", cfg)
    done = [r for r in recs if r.get("status") == "done"]
    failed = [r for r in recs if r.get("status") != "done"]

    doc = _Doc(f"SAGA-on-Anny run report: {run_dir.name}")
    doc.p(f"Run directory {run_dir.resolve()}; written {time.strftime('%Y-%m-%d %H:%M:%S')} by `synth report`.")
    doc.h("Run")
    info = [["sequences in manifest", len(recs)], ["done", len(done)], ["failed", len(failed)],
            ["evaluated", (ev or {}).get("num_evaluated", 0)]]
    if summary.get("wall_s") is not None:
        info.append(["wall time [s] (last generate call)", _fmt(summary["wall_s"])])
    flat = flatten(resolved)
    for k in ("preset", "objects", "count", "samples_per_placement", "frames", "grasp_source", "motion_source",
              "device", "render.enabled", "cameras.names", "render.resolution", "render.spp", "appearance.style",
              "seed", "workers", "shard", "executor"):
        if k in flat:
            info.append([f"config: {k}", flat[k]])
    if cfg.get("result"):
        info.append(["models used", ", ".join(f"{k}={v}" for k, v in cfg["result"].items()
                                              if k in ("grasp_source", "motion_source", "preset"))])
    doc.table(["", "value"], info)

    doc.h("Metrics beside the paper")
    doc.p("Paper values are SAGA's (Wu et al., ECCV 2022) on GRAB/AMASS with SMPL-X: not the same body model, "
          "objects or training data, so they are a reference point, not a like-for-like comparison. "
          "The 'better' column says which direction is better; n is the number of sequences (groups for APD).")
    doc.table(["metric", "ours", "paper", "better", "n", "paper row / note"], metric_rows(ev))
    if not done:
        doc.p("No sequence finished: there is nothing to evaluate or draw. See the failures below.")

    images: list[Path] = []

    def add(p: Optional[Path], caption: str):
        if p is not None and p.exists():
            images.append(p)
            doc.img(os.path.relpath(p, run_dir).replace(os.sep, "/"), caption)

    hist = fig_histograms(ev, recs, img_dir / "metric_histograms.png")
    if hist is not None:
        doc.h("Distributions")
        add(hist, "Per-sequence metrics (red dashed: the paper's mean where it reports one; black: our mean).")
    if done:
        from synth.report_human import add_section

        add_section(doc, ev, run_dir, img_dir, add)
    table = per_object_table(ev, recs)
    if table:
        doc.h("Per object")
        doc.table(["object", "attempted", "done", "evaluated", "grasp success", "success rate"],
                  [[o["object"], o["total"], o["done"], o["evaluated"], o["success"],
                    _fmt(o["success"] / o["evaluated"], 3) if o["evaluated"] else "n/a"] for o in table])
        if done:
            add(fig_per_object(table, img_dir / "per_object.png"),
                "Per object: fraction of attempts that finished, and grasp success of the evaluated ones.")
    doc.h("Stage timings")
    if summary.get("mean_stage_s"):
        doc.table(["stage", "mean seconds / sequence"], [[k, _fmt(v)] for k, v in sorted(summary["mean_stage_s"].items(),
                                                   key=lambda kv: (STAGES + (kv[0],)).index(kv[0]))])
    add(fig_timings(recs, img_dir / "stage_timings.png"), "Wall time per pipeline stage (seconds).")

    # a few sequences spread over the run, for the contact maps and the frame sheets
    step = max(1, len(done) // max(1, num_sequences))
    picks = [r["id"] for r in done[::step][:num_sequences]]
    motions: dict[str, dict] = {}
    from synth.sequence_io import read_motion

    for sid in picks:
        try:
            motions[sid] = read_motion(run_dir / "sequences" / sid)
        except (FileNotFoundError, ValueError) as exc:
            doc.p(f"{sid}: {exc}")
    if motions:
        doc.h("Contact maps")
        add(fig_contact(list(motions), motions, img_dir / "contact_maps.png"),
            "Predicted contact: object points coloured by object_contact (0 dark purple to 1 yellow), and the right hand "
            "at the last frame coloured by body_contact.")
        for sid in motions:
            add(fig_turntable(run_dir / "sequences" / sid / "contact", img_dir / f"contact_render_{sid}.png"),
                f"{sid}: Mitsuba contact turntable of the object (contact/*.png), four views.")
        doc.h("Frames")
        for sid in motions:
            meta = _read_json(run_dir / "sequences" / sid / "meta.json")
            add(fig_frames(run_dir / "sequences" / sid, motions[sid], cameras, img_dir / f"frames_{sid}.png"),
                f"{sid} ({meta.get('object', '?')}, group {meta.get('group', '?')}): frames 0, mid, last.")
            vids = sorted((run_dir / "sequences" / sid / "videos").glob("*.mp4"))
            if vids:
                doc.links(f"{sid} videos:", [(os.path.relpath(v, run_dir).replace(os.sep, "/"), v.stem) for v in vids])

    from render.gallery import gallery

    gal = gallery(run_dir, img_dir / "gallery.jpg", n=16)
    if gal is not None:
        doc.h("Gallery")
        add(gal, "16 random rendered frames of the run in the varied look (rooms, lights, skin tones, clothing).")

    doc.h(f"Failed sequences ({len(failed)})")
    if failed:
        doc.table(["id", "object", "group", "error", "message", "traceback"],
                  [[r["id"], r.get("object"), r.get("group"), (r.get("error") or {}).get("type", r.get("status")),
                    (r.get("error") or {}).get("message", ""), (r.get("error") or {}).get("traceback_file", "")]
                   for r in failed])
    else:
        doc.p("None.")
    if ev and ev.get("errors"):
        doc.p("Sequences marked done whose files could not be evaluated:")
        doc.table(["id", "error"], [[e["id"], e["error"]] for e in ev["errors"]])

    md, ht = run_dir / "report.md", run_dir / "report.html"
    md.write_text(doc.markdown())
    ht.write_text(doc.html())
    return {"html": ht, "md": md, "images": images, "eval": ev}
