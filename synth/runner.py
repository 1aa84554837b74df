"""Orchestration of `synth generate`: seeds, groups, resume, failures, workers, shards, Ray.

Work unit: a *group* = one object + placement + start pose with K samples
(`--samples-per-placement`), computed in one batched pipeline call. Sequence i
belongs to group i // K. Every random draw of group g comes from
SeedSequence([seed, g]), every sample's from SeedSequence([seed, g, k]), so any
sequence can be regenerated alone (`--only ID`) bit-identically.

Each sequence is written to OUT/sequences/.tmp-<id>-<pid>/ and renamed to
OUT/sequences/<id>/ with a DONE marker when complete; the parent process alone
appends to OUT/manifest.jsonl.
"""
from __future__ import annotations

import json
import os
import shutil
import sys
import time
import traceback
from pathlib import Path
from typing import Callable, Iterable, Optional

from synth import manifest
from synth.config import GenerateConfig, cpu_cores, parse_shard
from synth.config_io import ConfigError, config_diff, config_json, read_config_json
from synth.jsonio import json_default, write_json

STAGES = ("load", "grasp", "grasp_opt", "infill", "motion_opt", "write", "usd", "render")


def sequence_id(index: int) -> str:
    return f"seq_{index:05d}"


def index_of(seq_id: str) -> int:
    try:
        return int(seq_id.rsplit("_", 1)[1])
    except (IndexError, ValueError):
        raise ValueError(f"not a sequence id: {seq_id!r} (expected seq_NNNNN)") from None


def shard_indices(count: int, shard: Optional[str], k: int) -> list[int]:
    """Sequence indices of this shard: whole groups are assigned round-robin."""
    i, n = parse_shard(shard)
    n_groups = (count + k - 1) // k
    return [s for g in range(n_groups) if g % n == i for s in range(g * k, min(count, (g + 1) * k))]


def is_done(out: Path, seq_id: str) -> bool:
    return (out / "sequences" / seq_id / "DONE").exists()


# --------------------------------------------------------------------------- job (runs in a worker)
def run_group(cfg: GenerateConfig, group: int, indices: list[int]) -> list[dict]:
    """Compute one group and write its sequences; returns one manifest record per index."""
    import importlib

    # SYNTH_JOB names another module with compute_group(cfg, group, indices): the
    # orchestration tests plug in a light job; heavy imports stay in the worker.
    compute_group = importlib.import_module(os.environ.get("SYNTH_JOB", "synth.job")).compute_group

    out = Path(cfg.out)
    records = []
    t0 = time.time()
    try:
        for seq_id in (sequence_id(i) for i in indices):
            if seq_id in cfg.fail_on:
                raise RuntimeError(f"forced failure of {seq_id} (--fail-on)")
        results = compute_group(cfg, group, indices)
    except Exception as exc:  # one group's failure never stops the batch
        tb = traceback.format_exc()
        for i in indices:
            records.append(_failure_record(out, i, group, exc, tb, time.time() - t0))
        return records
    for i, res in zip(indices, results):
        if isinstance(res, Exception):
            records.append(_failure_record(out, i, group, res, getattr(res, "traceback", ""), time.time() - t0))
        else:
            records.append(res)
    return records


def _failure_record(out: Path, index: int, group: int, exc: BaseException, tb: str, elapsed: float) -> dict:
    seq_id = sequence_id(index)
    err_dir = out / "errors"
    err_dir.mkdir(parents=True, exist_ok=True)
    tb_file = err_dir / f"{seq_id}.txt"
    tb_file.write_text(tb or f"{type(exc).__name__}: {exc}\n")
    return {"id": seq_id, "index": index, "group": group, "status": "failed",
            "error": {"type": type(exc).__name__, "message": str(exc), "traceback_file": str(tb_file.relative_to(out))},
            "time_s": round(elapsed, 3), "pid": os.getpid()}


def commit_sequence(out: Path, seq_id: str, write: Callable[[Path], None]) -> Path:
    """Write a sequence atomically: into a temp folder, then rename into place with DONE."""
    seqs = out / "sequences"
    seqs.mkdir(parents=True, exist_ok=True)
    tmp = seqs / f".tmp-{seq_id}-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    write(tmp)
    (tmp / "DONE").write_text(time.strftime("%Y-%m-%dT%H:%M:%S") + "\n")
    final = seqs / seq_id
    if final.exists():
        shutil.rmtree(final)
    os.replace(tmp, final)
    return final


# --------------------------------------------------------------------------- driver (parent process)
def _threads_per_worker(workers: int) -> int:
    """torch threads per worker: OMP_NUM_THREADS when the user set it (a shared box), else the
    cores split between the configured workers (more threads than cores slows torch several-fold).
    Results depend on it: the same seed and threads per worker give the same motion bit for bit."""
    env = os.environ.get("OMP_NUM_THREADS", "")
    if env.isdigit() and int(env) > 0:
        return int(env)
    return max(1, cpu_cores() // max(1, workers))


def _worker_init(threads: int):
    import torch

    torch.set_num_threads(threads)
    # with more than one thread some CPU kernels sum in a varying order: the same seed then gave
    # motions up to 2-3 mm apart between runs (the demo's plate sequence; bit-identical with this flag
    # at the same thread count, no measurable cost). warn_only: an op without a deterministic kernel
    # warns instead of failing.
    torch.use_deterministic_algorithms(True, warn_only=True)


class _Progress:
    def __init__(self, total: int, json_mode: bool):
        self.json_mode = json_mode
        self.total = total
        self.stage_sum: dict[str, float] = {}
        self.counts = {"done": 0, "failed": 0, "skipped": 0}
        self.bar = None
        if not json_mode:
            from tqdm import tqdm

            self.bar = tqdm(total=total, unit="seq", dynamic_ncols=True, file=sys.stderr)

    def event(self, **kw):
        if self.json_mode:
            print(json.dumps({"t": round(time.time(), 3), **kw}, default=json_default), flush=True)

    def update(self, rec: dict):
        status = rec.get("status", "failed")
        self.counts[status] = self.counts.get(status, 0) + 1
        for k, v in (rec.get("timings") or {}).items():
            self.stage_sum[k] = self.stage_sum.get(k, 0.0) + float(v)
        if self.bar is not None:
            self.bar.update(1)
            n = max(1, self.counts["done"])
            post = {k: f"{v / n:.1f}s" for k, v in self.stage_sum.items() if k in ("grasp_opt", "motion_opt", "render")}
            post.update(done=self.counts["done"], failed=self.counts["failed"])
            self.bar.set_postfix(post)
            if status == "failed":
                self.bar.write(f"FAILED {rec['id']}: {rec['error']['type']}: {rec['error']['message']}")
        self.event(event="sequence", id=rec["id"], status=status, timings=rec.get("timings"),
                   error=rec.get("error"))

    def close(self):
        if self.bar is not None:
            self.bar.close()


def prepare_out(cfg: GenerateConfig) -> Path:
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    cfg_path = out / "config.json"
    new = config_json(cfg)
    has_sequences = any((out / "sequences").glob("seq_*/DONE"))
    try:
        old = read_config_json(cfg_path)
    except ConfigError as exc:
        if cfg.resume or cfg.only or has_sequences:
            raise SystemExit(f"synth generate: {exc}; use a new --out") from None
        old = None
    if old is not None:
        diff = config_diff(old.get("result", {}), new["result"])
        if diff and (cfg.resume or cfg.only):
            raise SystemExit(f"synth generate: {out} was made with another configuration; refusing to resume. "
                             f"Changed keys (docs/config.md):\n  " + "\n  ".join(diff)
                             + "\nUse a new --out, or the original options.")
    if not cfg.resume and not cfg.only and has_sequences:
        raise SystemExit(f"synth generate: {out} already holds sequences; pass --resume to continue it "
                         f"or choose a new --out")
    write_json(cfg_path, new)
    manifest.repair(out / "manifest.jsonl")
    _record_unlisted(out, max(1, cfg.samples_per_placement))
    # partial sequences from a killed run are redone
    for tmp in (out / "sequences").glob(".tmp-*") if (out / "sequences").exists() else []:
        shutil.rmtree(tmp, ignore_errors=True)
    return out


def _record_unlisted(out: Path, k: int) -> None:
    """A run killed between a sequence's commit (its DONE) and its manifest line leaves a finished
    sequence the manifest does not list as done, and --resume skips it: append its record, rebuilt
    from its meta.json ("recovered": true)."""
    seqs = out / "sequences"
    if not seqs.exists():
        return
    listed = manifest.latest(out / "manifest.jsonl")
    for done in sorted(seqs.glob("seq_*/DONE")):
        seq_id = done.parent.name
        if listed.get(seq_id, {}).get("status") == "done":
            continue
        try:
            meta = json.loads((done.parent / "meta.json").read_text())
        except (OSError, ValueError):
            meta = {}
        i = index_of(seq_id)
        rec = {"id": seq_id, "index": i, "group": i // k, "status": "done", "recovered": True,
               "object": meta.get("object"), "timings": meta.get("timings", {}), "metrics": meta.get("quality", {})}
        for key, src in (("placement", "placement"), ("seed", "sample_seed"), ("start_pose", "start_pose")):
            if src in meta:
                rec[key] = meta[src]
        manifest.append(out / "manifest.jsonl", rec)


def plan(cfg: GenerateConfig) -> list[tuple[int, list[int]]]:
    k = max(1, cfg.samples_per_placement)
    if cfg.only:
        wanted = sorted(index_of(s) for s in cfg.only)
    else:
        wanted = shard_indices(cfg.count, cfg.shard, k)
    groups: dict[int, list[int]] = {}
    out = Path(cfg.out)
    for i in wanted:
        if cfg.resume and not cfg.only and is_done(out, sequence_id(i)):
            continue
        groups.setdefault(i // k, []).append(i)
    return sorted(groups.items())


def _executor(cfg: GenerateConfig, work: list[tuple[int, list[int]]]) -> Iterable[list[dict]]:
    if cfg.executor == "ray":
        yield from _ray_executor(cfg, work)
        return
    if cfg.workers <= 1 or len(work) <= 1:
        # as many threads as each of cfg.workers would have: torch's CPU kernels give results that
        # depend on the thread count (1 vs 2 threads: motions up to 13 cm apart on a 2-core Xeon), so
        # `--only` and a one-group run must compute as the whole run's workers did
        _worker_init(_threads_per_worker(cfg.workers))
        for g, idx in work:
            yield run_group(cfg, g, idx)
        return
    import multiprocessing as mp

    threads = _threads_per_worker(cfg.workers)
    ctx = mp.get_context("spawn")
    with ctx.Pool(cfg.workers, initializer=_worker_init, initargs=(threads,), maxtasksperchild=20) as pool:
        futures = [pool.apply_async(run_group, (cfg, g, idx)) for g, idx in work]
        for f in futures:
            yield f.get()


def _ray_executor(cfg, work):
    try:
        import ray
    except ImportError:
        raise SystemExit("synth generate --executor ray: Ray is not installed (pip install 'saga-synth[ray]')")
    if not ray.is_initialized():
        ray.init(address=cfg.ray_address, ignore_reinit_error=True, include_dashboard=False,
                 log_to_driver=False, **({} if cfg.ray_address else {"num_cpus": max(1, cfg.workers)}))
    remote = ray.remote(num_cpus=1, max_retries=max(0, cfg.retries))(_ray_task)
    pending = [remote.remote(cfg, g, idx) for g, idx in work]
    while pending:
        ready, pending = ray.wait(pending, num_returns=1)
        yield ray.get(ready[0])


def _ray_task(cfg, group, indices):
    _worker_init(1)
    return run_group(cfg, group, indices)


def _source_notices(cfg: GenerateConfig) -> list[str]:
    """What `auto` will use in place of a learned model, and why (synth.models.source_notices)."""
    from synth.models import source_notices

    return source_notices(cfg.grasp_source, cfg.motion_source)


def generate(cfg: GenerateConfig) -> int:
    out = prepare_out(cfg)
    work = plan(cfg)
    total = sum(len(i) for _, i in work)
    k = max(1, cfg.samples_per_placement)
    all_idx = [sequence_id(i) for i in shard_indices(cfg.count, cfg.shard, k)] if not cfg.only else list(cfg.only)
    skipped = len(all_idx) - total
    notices = _source_notices(cfg) if total else []
    if cfg.log_format != "json":
        for line in notices:  # once per run, before the progress bar (the workers stay quiet)
            print(f"synth: {line}", file=sys.stderr)
    prog = _Progress(total, cfg.log_format == "json")
    prog.counts["skipped"] = skipped
    prog.event(event="start", out=str(out), sequences=total, skipped=skipped)
    for line in notices:
        prog.event(event="notice", message=line)
    t0 = time.time()
    attempts: dict[int, int] = {}
    queue = list(work)
    try:
        while queue:
            retry = []
            for records in _executor(cfg, queue):
                failed_idx = []
                for rec in records:
                    if rec["status"] == "failed" and attempts.get(rec["index"], 0) < cfg.retries \
                            and cfg.executor != "ray":
                        attempts[rec["index"]] = attempts.get(rec["index"], 0) + 1
                        failed_idx.append(rec["index"])
                        rec = {**rec, "status": "retrying"}
                        manifest.append(out / "manifest.jsonl", rec)
                        continue
                    manifest.append(out / "manifest.jsonl", rec)
                    prog.update(rec)
                if failed_idx:
                    retry.append((failed_idx[0] // k, failed_idx))
            queue = retry
    finally:
        prog.close()
    wall = time.time() - t0
    summary = {"done": prog.counts["done"], "failed": prog.counts["failed"], "skipped": skipped,
               "wall_s": round(wall, 1),
               "mean_stage_s": {s: round(v / max(1, prog.counts["done"]), 2) for s, v in prog.stage_sum.items()}}
    write_json(out / "summary.json", summary)
    prog.event(event="summary", **summary)
    if cfg.log_format != "json":
        print(format_summary(summary, out), file=sys.stderr)
    return 1 if prog.counts["failed"] else 0


def format_summary(s: dict, out: Path) -> str:
    lines = [f"\nsynth generate: {out}",
             f"  {'done':<10}{s['done']:>8}", f"  {'failed':<10}{s['failed']:>8}", f"  {'skipped':<10}{s['skipped']:>8}",
             f"  {'wall time':<10}{s['wall_s']:>7.1f}s", "  mean time per sequence and stage:"]
    for k, v in s["mean_stage_s"].items():
        lines.append(f"    {k:<12}{v:>8.2f}s")
    if s["failed"]:
        lines.append(f"  {s['failed']} sequence(s) failed: see {out}/manifest.jsonl and {out}/errors/")
    return "\n".join(lines)
