"""`synth eval grasp --weights A.pt[,B.pt...]`: whole-body grasps in the paper's Table 1 form.

For each object (default: the validation objects of `--data` found in the `--objects`
libraries, plus the built-in library) and one seeded placement per object (scenes.placement,
the `synth data grasps` height range; `--placements K`: K of them, seeds SEED..SEED+K-1),
n grasps (default 16, one batch) come from:
  - each model checkpoint (WholeGrasp-VAE, WholeGrasp-single, GrabNet-style), evaluated
      w/o opt.: bodies recovered from the sampled markers with E_fit + E_cont^g only (the
                paper's footnote; GrabNet-style: its decoded body parameters as they are),
      w/ opt.:  GraspPose-Opt (saga.grasp.optimize.grasp_pose_opt) with the model's contacts;
                models without contact outputs get the heuristic hand-contact term below;
  - the bootstrap synthesizer (saga.grasp.synthesize) for the same object and placement
    (an optimization method: one row, all n candidates, plus its quality-filter pass rate).
Metrics (saga.metrics, whole body mesh vs object mesh): APD of the 143 markers (m; w/o rows:
the sampled markers, w/ rows: the optimized bodies' markers), contact ratio (some body vertex
within 5 mm), interpenetration volume (cm^3) and depth (cm), means over samples then over
(object, placement) records; a model's APD is set beside the synthesizer's per unseen object as
the mean over its placements.
Seconds per grasp = (sampling + full GraspPose-Opt) / n, one batch of n.

WholeGrasp-single heuristic contact (paper appendix, E_cont^h): models without contact outputs
(single, GrabNet-style) are optimized with E_cont^h in place of the mutual contact term: hand
vertices whose prior contact rate C_h passes the cut and that lie within 2 cm of the object are
pulled onto it (saga.grasp.losses.heuristic_contact_loss). C_H is each right-hand vertex's rate of
being within 1 cm of the object over the training shards of `--data`. The cut is the paper's 0.7,
lowered to the 90th percentile of C_H when that is smaller (see heuristic_threshold).

Writes --json / --md, and with --sheet FILE.png five random samples for one unseen object in
the form of the paper's Fig. 5 (front and top views, hand close-up, object contact map).

This module is the command; synth.eval_grasp.evaluation evaluates, .tables writes the markdown and
JSON, .figures draws the sheet.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

# the evaluation's interface (benchmarks and notebooks call these; the command below uses some)
from synth.eval_grasp.evaluation import (BOOTSTRAP, LABELS, METRICS, PAPER_TABLE1, EvalConfig, EvalError,  # noqa: F401
                                         LoadedModel, Scene, aggregate, apd_by_object, body_metrics,
                                         compare_on_unseen, dataset_split, evaluate, evaluate_object, grasp_physics,
                                         hand_contact_prior, heuristic_threshold, load_models, make_scene, run_bootstrap,
                                         run_model, select_objects, summarize)
from synth.eval_grasp.figures import write_sheet
from synth.eval_grasp.tables import json_safe, markdown


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--weights", default=None, metavar="A.pt[,B.pt...]",
                   help="comma-separated WholeGrasp-VAE checkpoints (any kind: wholegrasp, single, grabnet); "
                        "default: the shipped saga/weights/wholegrasp.pt")
    p.add_argument("--data", type=Path, default=None, metavar="DIR",
                   help="grasp dataset folder: its validation objects are evaluated and its training shards give "
                        "the heuristic hand-contact prior of the models without contact outputs")
    p.add_argument("--objects", default="builtin", metavar="LIBS",
                   help="comma-separated object libraries to find objects in (folders or 'builtin'; default builtin)")
    p.add_argument("--object", nargs="+", default=None, metavar="ID",
                   help="evaluate these object ids only (default: the --data validation objects + the built-in library)")
    p.add_argument("--n", type=int, default=16, help="grasps per object and method, one batch (default 16)")
    p.add_argument("--seed", type=int, default=0, help="placement, body shape and sampling seed")
    p.add_argument("--placements", type=int, default=1, metavar="K",
                   help="placements per object, seeds SEED..SEED+K-1 (default 1); a model's APD is then set beside "
                        "the synthesizer's as each object's mean over its placements (one batch's APD varies by +-25%% between "
                        "placements)")
    p.add_argument("--height-range", default="0.7,1.5", help="object height range in m (as `synth data grasps`)")
    p.add_argument("--temperature", type=float, default=None, metavar="T",
                   help="prior temperature, z ~ N(0, T^2 I) (default: each weights record's sampling_temperature, "
                        "else 1, the paper's)")
    p.add_argument("--opt-steps", default="300,400,500", help="GraspPose-Opt steps per stage (default the paper's)")
    p.add_argument("--synth-steps", default="160,140", help="bootstrap synthesizer IK,closing steps")
    p.add_argument("--fast", action="store_true", help="reduced steps (GraspPose-Opt 60,80,100; synthesizer 50,40)")
    p.add_argument("--no-bootstrap", action="store_true", help="skip the bootstrap synthesizer rows")
    p.add_argument("--no-without", action="store_true",
                   help="skip the w/o-opt. rows of the marker models (their fit costs about as much as GraspPose-Opt)")
    p.add_argument("--no-volume", action="store_true", help="skip the interpenetration volume (mesh booleans)")
    p.add_argument("--physics", action="store_true",
                   help="also run the MuJoCo hold / squeeze / lift tests on every w/ opt. grasp (docs/physics.md)")
    p.add_argument("--friction", type=float, default=1.0, help="friction coefficient of --physics (default 1.0)")
    p.add_argument("--json", type=Path, default=None, metavar="FILE", help="write the results as JSON")
    p.add_argument("--md", type=Path, default=None, metavar="FILE", help="write the Table-1 markdown")
    p.add_argument("--sheet", type=Path, default=None, metavar="FILE.png",
                   help="five random samples for one unseen object (the paper's Fig. 5)")
    p.add_argument("--sheet-object", default=None, metavar="ID", help="object of the sheet (default: first unseen)")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads per process (default 1)")
    p.add_argument("--workers", type=int, default=1,
                   help="objects (and their placements) evaluated in parallel processes (default 1; s/grasp is per "
                        "process, so use at most one worker per free core)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args) -> int:
    import torch

    torch.set_num_threads(max(1, int(args.threads)))
    progress = None
    if not args.quiet:
        from tqdm import tqdm

        progress = lambda total: tqdm(total=total, unit="run", dynamic_ncols=True, file=sys.stderr)  # noqa: E731
    try:
        res, sheets, objects = evaluate(args, progress)
        if args.sheet is not None:
            res["sheet"] = write_sheet(args.sheet, res, sheets, objects, args.sheet_object)
    except EvalError as exc:
        print(f"synth eval grasp: {exc}", file=sys.stderr)
        return 2
    md = markdown(res)
    print(md)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(json_safe(res), indent=1) + "\n")
    if args.md:
        args.md.parent.mkdir(parents=True, exist_ok=True)
        args.md.write_text(md)
    return 0
