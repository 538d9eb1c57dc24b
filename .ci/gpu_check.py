#!/usr/bin/env python3
"""The cooperative-matrix GPU check (run by .ci/gpu-check): one pass over the prepared binaries
in .gpu/ that prints one summary table — device and shapes, coopmat vs portable vs twin
agreement, forward and training throughput at tiny and paper on both MLP paths, data-parallel
training (two sum groups on one device, on the device named twice, on every device), a measured
1280x720 paper-config frame (exact and --fast, PSNR between them), peak memory — into
$OUT/summary.md, with every command's output beside it. Each step has a time limit so the whole
check answers in one run under 8 minutes on a GPU.

--dry-run: the same steps at toy sizes (a 64x36 frame, a few iterations, the coopmat-named
tests only), for CI on lavapipe, so the script cannot rot. NERFPP_GPU_CHECK_RUNNER prefixes
every binary (CI: .ci/mesa-next, the lavapipe that lists cooperative matrices)."""

import json
import os
import re
import shlex
import statistics
import subprocess
import sys
import time

DRY = "--dry-run" in sys.argv[1:]
OUT = os.environ.get("OUT", "/tmp/gpu-check")
RUNNER = shlex.split(os.environ.get("NERFPP_GPU_CHECK_RUNNER", ""))
G = ".gpu"
os.makedirs(OUT, exist_ok=True)
T0 = time.time()
rows = []  # (section, item, result)
failed = []

# Sizes: the real check, and the dry run's toy ones.
S = dict(
    frame=(32, 18) if DRY else (1280, 720),
    bench_rays={"tiny": 256, "paper": 16} if DRY else {"tiny": 262144, "paper": 65536},
    repeats=1 if DRY else 3,
    train_iters=2 if DRY else 40,
    # Rays per step (None: the preset's, 128 tiny / 1,024 paper).
    train_rays={"tiny": 32, "paper": 8} if DRY else {"tiny": None, "paper": None},
    # The frame's model: the paper config (the dry run: the tiny one, same steps).
    frame_model="tests/fixtures/nerfnet_" + ("tiny" if DRY else "paper") + ".safetensors",
    train_scene=(16, 12) if DRY else (128, 96),
    # The dry run runs one quick test of each executable (the coopmat leg runs them all).
    test_filter=({"coopmat": "selection_falls_back", "coopmat_shapes": "shape_choice",
                  "culling": "compaction_with_nothing_left_out", "train_gpu": "coopmat"}
                 if DRY else {}),
    limit=(300 if DRY else 200),
)


def run(name, cmd, limit=None, env=None):
    """Runs cmd (through the runner), output to $OUT/name.txt; returns (rc, text, seconds)."""
    t = time.time()
    full = RUNNER + cmd
    e = dict(os.environ, **(env or {}))
    try:
        p = subprocess.run(full, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                           timeout=limit or S["limit"], env=e)
        rc, text = p.returncode, p.stdout
    except subprocess.TimeoutExpired as x:
        rc = 124
        text = (x.stdout or b"").decode() if isinstance(x.stdout, bytes) else (x.stdout or "")
        text += f"\n(timed out after {limit or S['limit']} s)"
    secs = time.time() - t
    with open(os.path.join(OUT, name + ".txt"), "w") as f:
        f.write("$ " + shlex.join(full) + "\n" + text)
    if rc != 0:
        failed.append(f"{name} (exit {rc})")
    print(f"[{time.time() - T0:6.1f} s] {name}: exit {rc}, {secs:.1f} s", flush=True)
    return rc, text, secs


def row(section, item, result):
    rows.append((section, item, result))


# 1. Device and shapes.
rc, info, _ = run("info", [f"{G}/nerfpp", "info"])
lines = [l.strip() for l in info.splitlines() if l.strip()]
row("device", "device", lines[0] if lines else f"none (exit {rc})")
for l in lines:
    if l.startswith("driver"):
        row("device", "driver", l[len("driver"):].strip())
    elif re.match(r"\d+x\d+x\d+ ", l):
        row("device", "cooperative-matrix shape", l)
    elif l.startswith("MLP path (--mlp auto)"):
        row("device", "MLP path (--mlp auto)", l[len("MLP path (--mlp auto)"):].strip())

# 2. Agreement: coopmat vs portable vs the fp16 twin, and the kernel tests.
flt = S["test_filter"]
for t in ["coopmat", "coopmat_shapes", "forward_oracle", "culling", "train_gpu", "grad_oracle"]:
    exe = f"{G}/test_{t}"
    if not os.path.exists(exe):
        row("tests", t, "missing from .gpu/ (run .ci/gpu-prepare)")
        failed.append(f"test_{t} missing")
        continue
    if DRY and t not in flt:
        continue
    rc, text, secs = run(f"test_{t}", [exe, "--nocapture", "--test-threads=1"] + ([flt[t]] if t in flt else []), limit=300)
    res = re.findall(r"test result: (\w+)\. (\d+) passed; (\d+) failed", text)
    summary = ", ".join(f"{p} passed, {f} failed" for _, p, f in res) or f"exit {rc}"
    row("tests", t, f"{summary} ({secs:.0f} s)")
    for m in re.finditer(r"coopmat (\w+) L(\d): vs portable max (\S+) msre (\S+); vs fp16 twin (\S+)", text):
        row("agreement", f"forward {m[1]} level {m[2]}",
            f"coopmat vs portable max {m[3]}, msre {m[4]}; vs fp16 twin max {m[5]}")
    for m in re.finditer(r"^(.*coopmat.*(?:max|rel).*)$", text, re.M):
        if t == "train_gpu":
            row("agreement", "backward", m[1].strip()[:140])

# 3. Forward throughput: tiny and paper, both MLP paths (bench, median of the repeats).
peak = 0
for preset in ["tiny", "paper"]:
    for mlp in ["portable", "coopmat"]:
        js = os.path.join(OUT, f"bench_{preset}_{mlp}.json")
        rc, text, _ = run(f"bench_{preset}_{mlp}", [
            f"{G}/nerfpp", "bench", "--preset", preset, "--rays", str(S["bench_rays"][preset]),
            "--repeats", str(S["repeats"]), "--mlp", mlp, "--json", js])
        if rc == 0:
            b = json.load(open(js))
            peak = max(peak, b.get("peak_device_bytes", 0))
            row("forward", f"{preset} --mlp {mlp}",
                f"{b['throughput']['rays_per_s']:.0f} rays/s, {b['throughput']['mlp_gflops']:.1f} GFLOP/s "
                f"({b['mlp_path']}); peak {b.get('peak_device_bytes', 0) / 2**20:.0f} MiB")
        else:
            row("forward", f"{preset} --mlp {mlp}", f"failed (exit {rc}, see bench_{preset}_{mlp}.txt)")

# 4. Training throughput: tiny and paper, both backward paths (median rays/s of steps 5..).
w, h = S["train_scene"]
scene = os.path.join(OUT, "scene")
run("synth_train", [f"{G}/nerfpp", "synth", "--out", scene, "--width", str(w), "--height", str(h)])
for preset in ["tiny", "paper"]:
    for mlp in ["portable", "coopmat"]:
        d = os.path.join(OUT, f"train_{preset}_{mlp}")
        rc, text, _ = run(f"train_{preset}_{mlp}", [
            f"{G}/nerfpp", "train", "--data", scene, "--out", d, "--preset", preset,
            "--iters", str(S["train_iters"]), "--eval-every", "0", "--checkpoint-every", "1000",
            "--mlp", mlp] + (["--rays", str(S["train_rays"][preset])] if S["train_rays"][preset] else []))
        try:
            r = [json.loads(l)["rays_per_s"] for l in open(os.path.join(d, "metrics.jsonl"))]
            r = r[4:] or r[-1:]
            rec = json.load(open(os.path.join(d, "train.json"))).get("recorded", {}).get("mlp", "?")
            row("training", f"{preset} --mlp {mlp}", f"{statistics.median(r):.0f} rays/s ({rec})")
        except (OSError, ValueError, KeyError):
            row("training", f"{preset} --mlp {mlp}", f"failed (exit {rc}, see train_{preset}_{mlp}.txt)")

# 4b. Data-parallel training (train --devices): one device with two sum groups, the device
# named twice (two logical devices) and every device of the machine (`all`), each with the
# same two groups: rays/s, the exchange's share of the step, and whether the model is the
# one-device run's bit for bit (the tensors' bytes of model.safetensors).
def tensors(path):
    """A safetensors file's tensors: name -> bytes (its metadata left out)."""
    b = open(path, "rb").read()
    n = int.from_bytes(b[:8], "little")
    head = json.loads(b[8:8 + n])
    return {k: b[8 + n + v["data_offsets"][0]:8 + n + v["data_offsets"][1]]
            for k, v in head.items() if k != "__metadata__"}


dp_rays = "64" if DRY else "1024"
base = None
for label, flags in [("one device, --sum-groups 2", []), ("--devices 0,0", ["--devices", "0,0"]),
                     ("--devices all", ["--devices", "all"])]:
    name = "train_dp_" + re.sub(r"[^a-z0-9]+", "_", label).strip("_")
    d = os.path.join(OUT, name)
    rc, text, _ = run(name, [
        f"{G}/nerfpp", "train", "--data", scene, "--out", d, "--preset", "tiny" if DRY else "paper",
        "--rays", dp_rays, "--iters", str(S["train_iters"] // 2 or 1), "--eval-every", "0",
        "--checkpoint-every", "1000", "--sum-groups", "2"] + flags)
    try:
        m = [json.loads(l) for l in open(os.path.join(d, "metrics.jsonl"))]
        r = [x["rays_per_s"] for x in m[2:] or m[-1:]]
        x = [x.get("exchange") or 0.0 for x in m[2:] or m[-1:]]
        t = tensors(os.path.join(d, "model.safetensors"))
        base = base or t
        same = "the same model" if t == base else "A DIFFERENT MODEL"
        row("training", f"{'tiny' if DRY else 'paper'} {label}",
            f"{statistics.median(r):.0f} rays/s, exchange {100 * statistics.median(x):.2f} % of the step, {same}")
        if t != base:
            failed.append(f"{name} (not bit-identical to one device)")
    except (OSError, ValueError, KeyError):
        row("training", f"{'tiny' if DRY else 'paper'} {label}", f"failed (exit {rc}, see {name}.txt)")

# 5. A measured paper-config frame, exact and --fast, and the PSNR between them.
fw, fh = S["frame"]
fscene = os.path.join(OUT, "frame_scene")
run("synth_frame", [f"{G}/nerfpp", "synth", "--out", fscene, "--width", str(fw), "--height", str(fh),
                    "--train", "1", "--test", "1", "--path", "1"])
model = S["frame_model"]
fcfg = "tiny" if DRY else "paper"
for kind, extra in [("exact", []), ("fast", ["--fast"])]:
    d = os.path.join(OUT, f"frame_{kind}")
    rc, text, secs = run(f"frame_{kind}", [f"{G}/nerfpp", "render", "--model", model, "--path", fscene,
                                          "--out", d, "--force"] + extra, limit=300)
    try:
        fr = json.load(open(os.path.join(d, "render.json")))
        peak = max(peak, fr.get("peak_device_bytes", 0))
        note = f"{fr['seconds_per_frame']:.2f} s per frame, {fr.get('mlp_evals_per_ray', 0):.0f} MLP evaluations per ray"
        frames = fr.get("frames") or []
        est = frames[0].get("estimate") if frames else None
        if kind == "fast":
            note += f", kept {frames[0]['flags'] if frames else '?'}"
            if est:
                note += f", estimated {est['psnr']:.1f} dB to exact (lower bound {est['psnr_lower']:.1f})"
        row("frame", f"{fw}x{fh} {fcfg} {kind}", f"{note}; {fr.get('peak_device_bytes', 0) / 2**20:.0f} MiB peak ({secs:.1f} s with start-up)")
    except (OSError, ValueError, KeyError, TypeError, IndexError):
        row("frame", f"{fw}x{fh} {fcfg} {kind}", f"failed (exit {rc}, see frame_{kind}.txt)")
if os.path.exists(f"{G}/frame_psnr"):
    rc, text, _ = run("frame_psnr", [f"{G}/frame_psnr", os.path.join(OUT, "frame_exact"),
                                     os.path.join(OUT, "frame_fast")])
    m = re.search(r"worst frame: (\S+) dB", text)
    row("frame", "--fast vs exact, measured PSNR (8-bit frames)", f"{m[1]} dB" if m else f"exit {rc}")

# 6. The benchmark suite's report (bench --suite), the format `bench --compare` puts beside
# another machine's (docs/PERFORMANCE.md, "Comparing machines"); kept in $OUT.
js = os.path.join(OUT, "bench_suite.json")
rc, text, _ = run("bench_suite", [f"{G}/nerfpp", "bench", "--suite", "--repeats", str(S["repeats"]),
                                  "--json", js], limit=600)
try:
    rep = json.load(open(js))
    for r in rep["results"]:
        extra = f", {r['psnr_to_exact']:.1f} dB to exact" if r.get("psnr_to_exact") is not None else ""
        gf = f", {r['mlp_gflops']:.0f} GFLOP/s" if r.get("mlp_gflops") is not None else ""
        row("suite", r["name"], f"{r['rays_per_second']:.0f} rays/s{gf}, {r['seconds_per_frame']:.3f} s per 1280x720{extra}")
except (OSError, ValueError, KeyError, TypeError):
    row("suite", "bench --suite", f"failed (exit {rc}, see bench_suite.txt)")

row("memory", "peak device memory (bench, frames)", f"{peak / 2**20:.0f} MiB")
try:
    import resource
    row("memory", "peak host RSS (largest step)", f"{resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024:.0f} MiB")
except ImportError:
    pass
row("check", "wall time", f"{time.time() - T0:.0f} s" + (" (dry run)" if DRY else ""))
row("check", "failed steps", ", ".join(failed) or "none")

table = ["| section | item | result |", "|---|---|---|"]
table += [f"| {a} | {b} | {c.replace('|', '/')} |" for a, b, c in rows]
text = "\n".join(table) + "\n"
open(os.path.join(OUT, "summary.md"), "w").write(text)
print("\n" + text)
sys.exit(1 if failed else 0)
