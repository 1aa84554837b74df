"""Denoising benchmark: image quality and cost of raw and OIDN-denoised renders.

On one frame of a generated sequence (body, object, pedestal, ground; both cameras) it renders a
high-spp reference per camera and pixel filter, then for each configuration the PSNR and SSIM
against it (sRGB, the PNG's values before 8-bit rounding), the PSNR between two renders with
different seeds (frame-to-frame flicker) and the seconds per frame and camera (wall and process
CPU, split into path tracing, AOV pass and denoiser). The configurations are timed round-robin,
so a change of load hits them alike:

    raw 16 spp 320x240 (Gaussian filter)        the old default, against a 320x240 reference
    raw N spp 640x480 (Gaussian filter)         plain renders at the new size
    N spp + OIDN 640x480 (box filter)           AOV pass + denoiser; the raw box-filtered input too

It saves a side-by-side crop (raw 4 spp | denoised 4 spp | reference) and, with --sequence,
renders the whole 61-frame two-camera sequence with labels at the current defaults; --stage-cpu
times each stage of that per-image work on its own in process CPU seconds.

    OMP_NUM_THREADS=1 .venv/bin/synth generate --objects builtin --count 1 --out runs/denoise_src --no-render
    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_denoise.py --seq runs/denoise_src/sequences/seq_00000 \\
        --image docs/media/denoise_comparison.png --sequence /tmp/bench_denoise_seq

Without --seq it uses benchmarks/bench_render.py's scene (an Anny rest body before a YCB can on a
pedestal). References are cached in --cache (they take the longest; --refs-only renders them alone,
--timing-only skips them). --appearance picks the sequence's look (studio, varied).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))


# -- metrics ---------------------------------------------------------------------------------------------
def srgb(linear: np.ndarray) -> np.ndarray:
    """Linear RGB -> sRGB in [0, 1] (the standard transfer curve, clipped)."""
    x = np.clip(np.asarray(linear, np.float64), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = float(np.mean((a - b) ** 2))
    return float("inf") if mse == 0 else 10.0 * np.log10(1.0 / mse)


def ssim(a: np.ndarray, b: np.ndarray) -> float:
    """Mean SSIM (Wang et al. 2004: Gaussian window sigma 1.5, K1 0.01, K2 0.03, data range 1) over
    pixels and channels."""
    from scipy.ndimage import gaussian_filter

    c1, c2 = 0.01 ** 2, 0.03 ** 2
    vals = []
    for ch in range(a.shape[-1]):
        x, y = a[..., ch], b[..., ch]
        f = lambda z: gaussian_filter(z, 1.5, truncate=3.5)  # noqa: E731  (11x11 window)
        mx, my = f(x), f(y)
        sxx, syy, sxy = f(x * x) - mx * mx, f(y * y) - my * my, f(x * y) - mx * my
        s = ((2 * mx * my + c1) * (2 * sxy + c2)) / ((mx * mx + my * my + c1) * (sxx + syy + c2))
        vals.append(s.mean())
    return float(np.mean(vals))


# -- scene and renders -------------------------------------------------------------------------------------
def load(seq: str | None, res: tuple[int, int], appearance: str | None = None):
    if seq:
        import inspect

        from synth.sequence_io import load_scene

        kw = {"appearance": appearance} if appearance and "appearance" in inspect.signature(load_scene).parameters \
            else {}
        return load_scene(Path(seq), resolution=res, **kw)
    from bench_render import realistic_scene

    return realistic_scene(61, *res)


def reference(r, cam: str, spp: int, cache: Path, key: str) -> np.ndarray:
    """Mean of spp/16 independent 16-spp renders (ldsampler, seeds 10000+i): bounded memory."""
    f = cache / f"{key}_{cam}_{r.width}x{r.height}_{r.rfilter}_{spp}.npy"
    if f.is_file():
        return np.load(f)
    acc = np.zeros((r.height, r.width, 3), np.float64)
    n = max(1, spp // 16)
    for i in range(n):
        acc += r.rgb_aovs(cam, spp=16, seed=10_000 + i)["color"] if r.rfilter == "box" else \
            r.rgb(cam, spp=16, seed=10_000 + i)
    img = (acc / n).astype(np.float32)
    cache.mkdir(parents=True, exist_ok=True)
    np.save(f, img)
    return img


def main() -> int:
    from _machine import machine_info

    from render.denoise import get_denoiser, version
    from render.mitsuba_renderer import Renderer
    from render.sequence import DEFAULT_RESOLUTION, DEFAULT_SPP

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seq", default=None, help="a sequence directory (default: bench_render's scene)")
    p.add_argument("--frame", type=int, default=50, help="frame to measure (default %(default)s)")
    p.add_argument("--cameras", default="first,third")
    p.add_argument("--ref-spp", type=int, default=512, help="reference samples per pixel (default %(default)s)")
    p.add_argument("--spps", default="1,2,4,8", help="denoised sample counts at 640x480 (default %(default)s)")
    p.add_argument("--raw-spps", default="4,16", help="raw (Gaussian) sample counts at 640x480 (default %(default)s)")
    p.add_argument("--qualities", default="fast,balanced,high",
                   help="OIDN qualities: the first at every --spps, the others at 4 spp (default %(default)s)")
    p.add_argument("--repeat", type=int, default=3, help="timed renders per configuration and camera")
    p.add_argument("--cache", default="/tmp/bench_denoise_cache", help="where references are kept")
    p.add_argument("--refs-only", action="store_true", help="only render (and cache) the references")
    p.add_argument("--timing-only", action="store_true", help="no references, PSNR or SSIM (flicker still)")
    p.add_argument("--appearance", default=None, help="the sequence's appearance style, where load_scene has them")
    p.add_argument("--image", default=None, help="write the raw 4 | denoised 4 | reference crop here")
    p.add_argument("--crop-camera", default="third")
    p.add_argument("--sequence", default=None, help="render the whole sequence at the defaults into this folder")
    p.add_argument("--sequence-baseline", action="store_true",
                   help="with --sequence, also at the old defaults (into SEQUENCE/old)")
    p.add_argument("--stage-cpu", default=None,
                   help="frames (e.g. 10,20,30,40,50) to render one stage at a time at the defaults, reporting each "
                        "stage's process CPU seconds per image (path tracing, AOV pass, denoiser, labels, EXR, PNG)")
    args = p.parse_args()
    print(f"command: {' '.join(sys.argv)}")
    print(f"date: {time.strftime('%Y-%m-%d %H:%M')}")
    print(f"machine: {machine_info()}")
    print(f"load average at start: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(f"pyoidn {version()}, defaults: {DEFAULT_RESOLUTION[0]}x{DEFAULT_RESOLUTION[1]}, {DEFAULT_SPP} spp")
    if get_denoiser() is None:
        print("OIDN is unusable here")
        return 1

    cams = [c for c in args.cameras.split(",") if c]
    cache = Path(args.cache)
    key = (Path(args.seq).name if args.seq else "bench_render") + (f"_{args.appearance}" if args.appearance else "")
    lo, hi = (320, 240), (640, 480)
    s_lo, s_hi = load(args.seq, lo, args.appearance), load(args.seq, hi, args.appearance)
    r_lo = Renderer(s_lo, resolution=lo, spp=16, cameras=cams)
    r_hi = Renderer(s_hi, resolution=hi, spp=4, cameras=cams)  # Gaussian, no denoiser
    r_box = Renderer(s_hi, resolution=hi, spp=4, cameras=cams, denoise=True)  # box filter
    for r in (r_lo, r_hi, r_box):
        r.set_frame(args.frame)
    t0 = time.perf_counter()
    need = [("lo", r_lo), ("box", r_box)] + ([("hi", r_hi)] if args.raw_spps else [])
    refs = {} if args.timing_only else {
        (c, name): reference(r, c, args.ref_spp, cache, f"{key}_f{args.frame}") for c in cams for name, r in need}
    if refs:
        print(f"references ({args.ref_spp} spp, cached in {cache}): {time.perf_counter() - t0:.0f} s")
    if args.refs_only:
        return 0

    clock = lambda: (time.perf_counter(), time.process_time())  # noqa: E731
    rows, crops = [], {}
    denoisers = {q: get_denoiser(q) for q in args.qualities.split(",")}

    configs = []  # (label, run, reference key), measured round-robin so that load drifts hit all alike

    def measure(label, run, ref_key):
        configs.append((label, run, ref_key))

    def run_all():
        for label, run, _ in configs:  # warm-up: JIT kernels for each camera and sample count
            for c in cams:
                run(c, 1)
        tot = {label: {} for label, _, _ in configs}
        q = {label: {"psnr": [], "ssim": []} for label, _, _ in configs}
        loads = []
        for rep in range(args.repeat):
            loads.append(os.getloadavg()[0])
            for label, run, ref_key in configs:
                for c in cams:
                    parts, img = run(c, 100 + rep)
                    for k, v in parts.items():
                        tot[label][k] = tot[label].get(k, np.zeros(2)) + v
                    if rep == 0:
                        crops[(label, c)] = img
                        if refs:
                            a, b = srgb(img), srgb(refs[(c, ref_key)])
                            q[label]["psnr"].append(psnr(a, b))
                            q[label]["ssim"].append(ssim(a, b))
                    elif rep == 1:  # the same frame with another seed: what changes frame to frame (flicker)
                        q[label].setdefault("seed", []).append(psnr(srgb(img), srgb(crops[(label, c)])))
        n = args.repeat * len(cams)
        for label, _, _ in configs:
            row = {"config": label, **{f"psnr_{c}": round(v, 2) for c, v in zip(cams, q[label]["psnr"])},
                   **{f"ssim_{c}": round(v, 4) for c, v in zip(cams, q[label]["ssim"])},
                   **{f"seed_psnr_{c}": round(v, 2) for c, v in zip(cams, q[label].get("seed", []))}}
            for k, v in tot[label].items():
                row[f"{k}_wall_s"], row[f"{k}_cpu_s"] = round(v[0] / n, 3), round(v[1] / n, 3)
            rows.append(row)
            print(json.dumps(row), flush=True)
        print(f"load average during the timed rounds: {min(loads):.2f}-{max(loads):.2f} (now {os.getloadavg()[0]:.2f})")

    def plain(r, spp):
        def run(c, seed):
            a, ac = clock()
            img = r.rgb(c, spp=spp, seed=seed)
            b, bc = clock()
            return {"total": np.array([b - a, bc - ac])}, img
        return run

    boxes = {4: r_box}

    def denoised(spp, dn, raw_only=False):
        if spp not in boxes:  # the sampler follows the sample count (ldsampler only for powers of 4)
            boxes[spp] = Renderer(s_hi, resolution=hi, spp=spp, cameras=cams, denoise=True)
            boxes[spp].set_frame(args.frame)
        r = boxes[spp]
        aov_integrator = r.mi.load_dict({"type": "aov", "aovs": "albedo:albedo,nn:sh_normal"})

        def run(c, seed):  # Renderer.rgb_aovs + the denoiser, each stage timed
            a, ac = clock()
            col = r.mi.render(r.mi_scene, sensor=r._sensors[c], spp=spp, seed=r._seed(seed))
            col = np.array(col, np.float32)[..., :3]
            b, bc = clock()
            if raw_only:
                return {"render": np.array([b - a, bc - ac]), "total": np.array([b - a, bc - ac])}, col
            aov = r.mi.render(r.mi_scene, sensor=r._sensors[c], integrator=aov_integrator, spp=spp,
                              seed=r._seed(seed))
            aov = np.array(aov, np.float32)
            e, ec = clock()
            out = dn(col, aov[..., :3], aov[..., 3:6])
            f, fc = clock()
            return {"render": np.array([b - a, bc - ac]), "aov": np.array([e - b, ec - bc]),
                    "denoise": np.array([f - e, fc - ec]), "total": np.array([f - a, fc - ac])}, out
        return run

    measure("raw 16 spp 320x240 gaussian (old default)", plain(r_lo, 16), "lo")
    for spp in (int(x) for x in args.raw_spps.split(",") if x):
        measure(f"raw {spp} spp 640x480 gaussian", plain(r_hi, spp), "hi")
    measure("raw 4 spp 640x480 box (denoiser input)", denoised(4, None, raw_only=True), "box")
    for i, (q, dn) in enumerate(denoisers.items()):  # the other qualities at 4 spp only
        for spp in ((int(x) for x in args.spps.split(",") if x) if i == 0 else (4,)):
            measure(f"{spp} spp + OIDN {q} 640x480 box", denoised(spp, dn), "box")
    run_all()

    if args.image and refs:
        from PIL import Image

        c = args.crop_camera
        dn_label = next(lb for lb, cc in crops if cc == c and lb.startswith("4 spp + OIDN"))
        panels = [crops[("raw 4 spp 640x480 box (denoiser input)", c)], crops[(dn_label, c)], refs[(c, "box")]]
        H, W = panels[0].shape[:2]
        seg = r_box.labels(c)["segmentation"]
        ys, xs = np.nonzero(seg >= 2)  # support, object, body
        cy, cx = int(np.median(ys)), int(np.median(xs))
        ch, cw = 240, 200
        y0, x0 = int(np.clip(cy - ch // 2, 0, H - ch)), int(np.clip(cx - cw // 2, 0, W - cw))
        tiles = [(srgb(img[y0:y0 + ch, x0:x0 + cw]) * 255 + 0.5).astype(np.uint8) for img in panels]
        gap = np.full((ch, 4, 3), 255, np.uint8)
        strip = np.concatenate([tiles[0], gap, tiles[1], gap, tiles[2]], 1)
        big = np.kron(strip, np.ones((2, 2, 1), np.uint8))  # 2x nearest-neighbour, to see the grain
        Path(args.image).parent.mkdir(parents=True, exist_ok=True)
        Image.fromarray(big).save(args.image)
        print(f"crop ({c}, frame {args.frame}, rows {y0}-{y0 + ch}, cols {x0}-{x0 + cw}, shown 2x): raw 4 spp | "
              f"{dn_label} | {args.ref_spp} spp reference -> {args.image}")

    if args.stage_cpu:
        stage_cpu(load(args.seq, hi, args.appearance), cams, [int(f) for f in args.stage_cpu.split(",") if f])

    if args.sequence:
        from render.sequence import render_sequence

        runs = [("defaults", Path(args.sequence), DEFAULT_RESOLUTION, {})]
        if args.sequence_baseline:
            runs.append(("old defaults (320x240, 16 spp, no denoiser)", Path(args.sequence) / "old", lo,
                         {"spp": 16, "denoise": False}))
        for name, dst, res, kw in runs:
            print(f"sequence at the {name}: {s_hi.num_frames} frames x {len(cams)} cameras with labels, load before "
                  f"{os.getloadavg()[0]:.2f}", flush=True)
            scene = load(args.seq, res, args.appearance)
            a, ac = clock()
            t = render_sequence(scene, dst, cameras=cams, resolution=res, progress=False, **kw)
            b, bc = clock()
            t["wall_s"], t["cpu_s"] = b - a, bc - ac
            print("  timings:", json.dumps({k: (round(v, 2) if isinstance(v, float) else v) for k, v in t.items()}))
            print(f"  load after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}", flush=True)
    return 0


def stage_cpu(scene, cams: list[str], frames: list[int]) -> None:
    """Each stage of render.sequence's per-image work run on its own at the defaults (no writer
    thread), process CPU seconds (all threads) per image: median over frames and cameras."""
    import tempfile

    from PIL import Image

    from render.exposure import prepare
    from render.exr import write_frame_exr
    from render.mitsuba_renderer import Renderer
    from render.sequence import DEFAULT_RESOLUTION, DEFAULT_SPP, PNG_LEVEL, to_srgb8

    tmp = Path(tempfile.mkdtemp(prefix="stage_cpu_"))
    prepare(scene, tmp)
    r = Renderer(scene, resolution=DEFAULT_RESOLUTION, spp=DEFAULT_SPP, cameras=cams, denoise=True)
    for c in cams:  # JIT kernels compiled outside the timings
        r.denoised(r.rgb_aovs(c))
        r.labels(c)
    cpu = {k: [] for k in ("update", "path", "aov", "denoise", "labels", "exr", "png")}
    for f in frames:
        a = time.process_time()
        r.set_frame(f)
        cpu["update"].append((time.process_time() - a) / len(cams))
        for c in cams:
            r._prepare(c)
            a = time.process_time()
            col = np.array(r.mi.render(r.mi_scene, sensor=r._sensors[c], spp=r.spp, seed=r._seed()), np.float32)
            b = time.process_time()
            g = np.array(r.mi.render(r.mi_scene, sensor=r._sensors[c], integrator=r._aov_integrator, spp=r.spp,
                                     seed=r._seed()), np.float32)  # what Renderer.rgb_aovs renders
            t0 = time.process_time()
            den = r.denoised({"color": col[..., :3], "albedo": g[..., 0:3], "normal": g[..., 3:6]})
            t1 = time.process_time()
            lab = r.labels(c)
            t2 = time.process_time()
            write_frame_exr(tmp / f"{c}_{f}.exr", den, lab)
            t3 = time.process_time()
            Image.fromarray(to_srgb8(den)).save(tmp / f"{c}_{f}.png", compress_level=PNG_LEVEL)
            t4 = time.process_time()
            for k, v in (("path", b - a), ("aov", t0 - b), ("denoise", t1 - t0), ("labels", t2 - t1), ("exr", t3 - t2),
                         ("png", t4 - t3)):
                cpu[k].append(v)
    row = {k: round(float(np.median(v)), 3) for k, v in cpu.items()}
    row["sum"] = round(sum(row.values()), 3)
    print(f"stage CPU-s per image (frames {frames}, cameras {cams}, median): {json.dumps(row)}", flush=True)


if __name__ == "__main__":
    sys.exit(main())
