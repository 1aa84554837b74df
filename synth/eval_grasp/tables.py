"""The results of `synth eval grasp` as the Table-1 markdown and as JSON."""
from __future__ import annotations

import numpy as np

from synth.eval_grasp.evaluation import BOOTSTRAP, PAPER_TABLE1, _rows


def _fmt(x: float, nd: int) -> str:
    return "n/a" if x is None or not np.isfinite(x) else f"{x:.{nd}f}"


def markdown(res: dict) -> str:
    s = res["settings"]
    lines = [f"# Whole-body grasp evaluation (Table 1 form)", "",
             f"{s['n']} grasps per object and method, {_placements_text(s)}, heights "
             f"{s['height_range'][0]}-{s['height_range'][1]} m); GraspPose-Opt steps {tuple(s['opt_steps'])}, "
             f"synthesizer steps {tuple(s['synth_steps'])}; prior temperature "
             f"{', '.join(f'{t:g}' for t in s.get('temperatures', [])) or '1'}; {s['threads']} torch thread(s) on "
             f"{s['machine']} (load average at start {s['load_average']}).",
             "w/o opt.: bodies fitted to the sampled markers with E_fit + E_cont^g only (GrabNet-style: decoded "
             "parameters as they are). APD [m] of the 143 markers: sampled markers for w/o rows, the optimized "
             "bodies' markers for w/ rows. Contact: some body vertex within 5 mm of the object mesh. "
             "s/grasp: sampling + GraspPose-Opt (synthesizer: its whole run), batch of n, wall clock (process CPU "
             "time in brackets: about what an idle core takes at 1 thread). "
             "Filter: share passing the bootstrap dataset's quality filter (saga.grasp.labels).", ""]
    for title, key in (("Unseen (validation) objects", "unseen"), ("All evaluated objects", "all")):
        agg = res["summary"][key]
        if not agg.get("objects"):
            continue
        lines += [f"## {title}: {', '.join(agg['objects'])}", "",
                  "| Method | APD ↑ | Contact ratio ↑ | Inter. vol. [cm³] ↓ | Inter. depth [cm] ↓ | s / grasp (CPU) "
                  "| filter pass |",
                  "|---|---|---|---|---|---|---|"]
        for name, var in _rows([r for r in res["objects"] if r["unseen"] or key == "all"]):
            r = agg[name][var]
            label = name if name == BOOTSTRAP else f"{name} {'w/o' if var == 'without' else 'w/'} opt."
            sec = (f"{_fmt(r['seconds_per_grasp'], 2)} ({_fmt(r['cpu_seconds_per_grasp'], 2)})"
                   if var == "with" else "-")
            lines.append(f"| {label} | {_fmt(r['apd'], 3)} | {_fmt(r['contact_ratio'], 3)} | "
                         f"{_fmt(r['volume_cm3'], 2)} | {_fmt(r['depth_cm'], 2)} | {sec} | "
                         f"{_fmt(r['accepted_rate'], 2)} |")
            if name == BOOTSTRAP:
                lines.append(f"| {BOOTSTRAP}, accepted grasps only (APD) | {_fmt(r['apd_accepted'], 3)} "
                             f"| | | | | |")
        lines.append("")
    lines += ["## Per object and placement, w/ opt.", "",
              "| Object | seed | unseen | Method | APD | Contact | Vol. [cm³] | Depth [cm] |", "|---|---|---|---|---|---|---|---|"]
    for r in res["objects"]:
        for name, mr in r["methods"].items():
            w = mr["with"]
            lines.append(f"| {r['object']} | {r.get('seed', s['seed'])} | {'yes' if r['unseen'] else 'no'} | {name} | "
                         f"{_fmt(w['apd'], 3)} | {_fmt(w['contact_ratio'], 2)} | {_fmt(w['volume_cm3'], 2)} | "
                         f"{_fmt(w['depth_cm'], 2)} |")
    lines += _physics_markdown(res)
    lines += ["", "## Unseen objects, w/ opt.: beside the paper and the synthesizer", ""]
    for name, c in res["comparison"].items():
        if not isinstance(c, dict):
            lines.append(f"- {c}")
            continue
        f, pp = c["figures"], c["paper"]
        lines.append(f"- {name}: contact {_fmt(f['contact_ratio'], 3)} (paper {pp['contact_ratio']:g}), volume "
                     f"{_fmt(f['volume_cm3'], 2)} cm³ (paper {pp['volume_cm3']:g}), depth {_fmt(f['depth_cm'], 2)} cm "
                     f"(paper {pp['depth_cm']:g}), {_fmt(f['seconds_per_grasp'], 1)} s per grasp "
                     f"({_fmt(f['cpu_seconds_per_grasp'], 1)} s CPU)")
        for oid, o in c["apd_by_object"].items():
            lines.append(f"  - APD on {oid}: {o['model']:.3f} vs the synthesizer's {o['bootstrap']:.3f} "
                         f"(mean of {o['placements']} placement(s); at least as high at {o['wins']})")
    lines += ["", "Paper (GRAB, SMPL-X), for orientation: " + "; ".join(
        f"{k} {v[0]} / {v[1]} / {v[2]} / {v[3]}" for k, v in PAPER_TABLE1.items()), ""]
    return "\n".join(lines)


def _physics_markdown(res: dict) -> list[str]:
    """Hold / lift rates of the w/ opt. grasps per object, placement and method (--physics)."""
    recs = [(r, name, mr["physics"]) for r in res["objects"] for name, mr in r["methods"].items() if "physics" in mr]
    if not recs:
        return []
    lines = ["", f"## Physics, w/ opt. (MuJoCo, friction {res['settings'].get('friction')}; docs/physics.md)", "",
             "| Object | seed | Method | static hold | squeeze hold | lift | squeeze displ. median / p90 [cm] "
             "| not simulated |", "|---|---|---|---|---|---|---|---|"]
    for r, name, p in recs:
        d = p.get("squeeze_displacement") or {}
        disp = ("n/a" if d.get("median_m") is None else f"{100 * d['median_m']:.1f} / {100 * d['p90_m']:.1f}")
        bad = ", ".join(f"{k} {v}" for k, v in sorted(p.get("statuses", {}).items()) if k != "ok") or "-"
        lines.append(f"| {r['object']} | {r.get('seed', res['settings']['seed'])} | {name} | "
                     f"{_fmt(p['static_hold_rate'], 2)} | {_fmt(p['squeeze_hold_rate'], 2)} | "
                     f"{_fmt(p['lift_rate'], 2)} | {disp} | {bad} |")
    return lines


def _placements_text(s: dict) -> str:
    k = int(s.get("placements", 1))
    return (f"one placement per object (seed {s['seed']}" if k == 1 else
            f"{k} placements per object (seeds {s['seed']}-{s['seed'] + k - 1}, each its own body shapes and samples")


def json_safe(o):
    """JSON-safe: NaN -> None, numpy -> python."""
    if isinstance(o, dict):
        return {k: json_safe(v) for k, v in o.items() if not k.startswith("_")}
    if isinstance(o, (list, tuple)):
        return [json_safe(v) for v in o]
    if isinstance(o, (np.floating, float)):
        return None if not np.isfinite(o) else float(o)
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, np.bool_):
        return bool(o)
    return o
