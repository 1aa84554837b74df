"""`synth data grasps`: build the bootstrap whole-body grasp dataset (sharded, resumable).

    synth data grasps --objects ../shared/data/objects/ycb,builtin --count 5000 --out data/grasps [--workers 2]
    python -m synth.grasp_data ...   (same arguments)

Work is split into jobs (object, batch index); each job writes `<out>/<object>/b<k>.npz`
atomically (tmp + rename) and is skipped when that file exists, so an interrupted build
resumes where it stopped. Batches go round-robin over the objects until the accepted
count reaches --count (counted from the shards on disk). `<out>/summary.json` is
rewritten after every shard.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--objects", required=True,
                        help="comma-separated object folders (YCB/HO3D/flat layouts) or 'builtin'")
    parser.add_argument("--count", type=int, required=True, help="accepted grasps to reach")
    parser.add_argument("--out", required=True, help="dataset folder (npz shards + summary.json)")
    parser.add_argument("--workers", type=int, default=1, help="parallel worker processes (1 thread each)")
    parser.add_argument("--batch", type=int, default=16, help="grasp candidates optimized together")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--height-range", default="0.7,1.5", help="object height range in m (default %(default)s)")
    parser.add_argument("--max-batches", type=int, default=None, help="stop after this many new batches")
    parser.add_argument("--quiet", action="store_true")


def _load_all(spec: str):
    from scenes.objects import load_objects

    objs = []
    for root in [s for s in spec.split(",") if s]:
        found, errors = load_objects(root)
        for e in errors:
            print(f"synth data grasps: skipping {e}", file=sys.stderr)
        objs += found
    seen = set()
    out = []
    for o in objs:
        if o.id in seen:
            print(f"synth data grasps: duplicate object id {o.id}; keeping the first", file=sys.stderr)
            continue
        seen.add(o.id)
        out.append(o)
    return out


def _shard_path(out: Path, oid: str, k: int) -> Path:
    return out / oid / f"b{k:05d}.npz"


def _count_accepted(out: Path) -> tuple[int, dict]:
    import numpy as np

    total, per = 0, {}
    for f in out.rglob("b*.npz"):
        with np.load(f, allow_pickle=False) as z:
            n = len(z["markers"])
        total += n
        per[f.parent.name] = per.get(f.parent.name, 0) + n
    return total, per


_WORKER = {}


def _init_worker(spec: str):
    import torch

    torch.set_num_threads(1)
    _WORKER["objects"] = {o.id: o for o in _load_all(spec)}
    _WORKER["prepared"] = {}


def _job(args) -> tuple[str, int, int, int, float, dict]:
    oid, k, seed, batch, hr, out = args
    import numpy as np

    from saga.body.model import default_body
    from saga.grasp.dataset import build_grasp_batch
    from saga.grasp.synthesize import prepare_object
    from scenes.placement import sample_phenotype, sample_placement

    t0 = time.time()
    obj = _WORKER["objects"][oid]
    if oid not in _WORKER["prepared"]:
        _WORKER["prepared"][oid] = prepare_object(obj)
    g = _WORKER["prepared"][oid]
    rng = np.random.default_rng([seed, k, sum(map(ord, oid))])
    pls = [sample_placement(rng, obj, height_range=hr) for _ in range(batch)]
    phen = np.stack([sample_phenotype(rng) for _ in range(batch)])
    shard = build_grasp_batch(default_body(), g, pls, phen, seed=int(rng.integers(2 ** 31)))
    path = _shard_path(Path(out), oid, k)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npz")
    np.savez_compressed(tmp, **shard)
    os.replace(tmp, path)
    rej = dict(zip(shard["rejected_reasons"].tolist(), shard["rejected_counts"].tolist()))
    return oid, k, len(shard["markers"]), batch, time.time() - t0, rej


def _write_summary(out: Path, stats: dict):
    tmp = out / "summary.json.tmp"
    tmp.write_text(json.dumps(stats, indent=1, sort_keys=True))
    os.replace(tmp, out / "summary.json")


def run(args) -> int:
    from tqdm import tqdm

    from saga.grasp.dataset import object_split

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    try:
        objects = _load_all(args.objects)
    except Exception as exc:  # noqa: BLE001 - ObjectError and friends: name the folder
        print(f"synth data grasps: {exc}", file=sys.stderr)
        return 2
    if not objects:
        print(f"synth data grasps: no usable objects in {args.objects}", file=sys.stderr)
        return 2
    hr = tuple(float(x) for x in args.height_range.split(","))
    ids = sorted(o.id for o in objects)
    have, _ = _count_accepted(out)
    stats_path = out / "summary.json"
    stats = json.loads(stats_path.read_text()) if stats_path.exists() else {}
    stats.setdefault("tried", 0)
    stats.setdefault("rejected", {})
    stats.setdefault("seconds", 0.0)
    stats["split"] = {o: object_split(o) for o in ids}
    stats["objects"] = ids

    def jobs():
        k = 0
        while True:
            for oid in ids:
                if not _shard_path(out, oid, k).exists():
                    yield (oid, k, args.seed, args.batch, hr, str(out))
            k += 1

    bar = tqdm(total=args.count, initial=min(have, args.count), disable=args.quiet, unit="grasp")
    done_batches = 0
    gen = jobs()
    t_start = time.time()

    def account(res):
        nonlocal have, done_batches
        oid, k, n_acc, n_try, secs, rej = res
        have += n_acc
        done_batches += 1
        stats["tried"] += n_try
        stats["seconds"] += secs
        for r, c in rej.items():
            stats["rejected"][r] = stats["rejected"].get(r, 0) + int(c)
        total, per = _count_accepted(out)
        stats["accepted"], stats["per_object"] = total, per
        stats["wall_minutes_this_run"] = (time.time() - t_start) / 60
        stats["accepted_per_minute_this_run"] = (have - have0) / max(stats["wall_minutes_this_run"], 1e-9)
        _write_summary(out, stats)
        bar.update(min(n_acc, max(args.count - bar.n, 0)))
        bar.set_postfix(obj=oid, acc=f"{n_acc}/{n_try}")

    have0 = have
    limit = args.max_batches
    if args.workers <= 1:
        _init_worker(args.objects)
        while have < args.count and (limit is None or done_batches < limit):
            account(_job(next(gen)))
    else:
        import multiprocessing as mp

        ctx = mp.get_context("spawn")
        with ctx.Pool(args.workers, initializer=_init_worker, initargs=(args.objects,)) as pool:
            pending = []
            while True:
                while len(pending) < args.workers and have < args.count and (
                        limit is None or done_batches + len(pending) < limit):
                    pending.append(pool.apply_async(_job, (next(gen),)))
                if not pending:
                    break
                pending[0].wait()
                account(pending.pop(0).get())
    bar.close()
    print(f"{have} accepted grasps in {out} ({stats.get('accepted_per_minute_this_run', 0):.1f}/min this run)")
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="synth data grasps", description=__doc__.split("\n")[0])
    add_arguments(p)
    return run(p.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
