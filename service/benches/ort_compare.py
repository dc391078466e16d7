"""Time onnxruntime on the bundle's region networks with the shapes the Rust bench uses.

Single-threaded (intra/inter op threads = 1) so that it compares with tract on one core:
    taskset -c 0 /root/.cache/facedit/venv/bin/python service/benches/ort_compare.py [bundle_dir]
Prints the same statistics as `benches/pipeline.rs` (median, p10, p90, mean in ms). With `--ops`,
prints instead onnxruntime's time per op kind at T=304 (or `$FACEDIT_OPS_FRAMES`) from its
profiler, as the Rust bench's `-- ops` section does for tract. `$FACEDIT_LENGTHS` (say `1024`)
times only those window lengths, so that short runs of both benches can be alternated.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import onnxruntime as ort

# Window lengths timed; `$FACEDIT_LENGTHS` (comma-separated) for others, as in the Rust bench.
LENGTHS = tuple(int(v) for v in os.environ.get("FACEDIT_LENGTHS", "64,128,202,512,1024").split(","))
MULTIPLE_DEFAULT = 8


def bench(label: str, fn, budget_s: float) -> float:
    """Runs `fn` for about `budget_s` after a warm-up; prints and returns the median (ms)."""
    for _ in range(10):
        fn()
    samples = []
    start = time.perf_counter()
    while time.perf_counter() - start < budget_s or len(samples) < 20:
        t = time.perf_counter()
        fn()
        samples.append((time.perf_counter() - t) * 1e3)
    samples.sort()
    q = lambda p: samples[int((len(samples) - 1) * p)]  # noqa: E731
    mean = sum(samples) / len(samples)
    print(f"{label:<52} median {q(0.5):>8.3f} ms  p10 {q(0.1):>8.3f}  p90 {q(0.9):>8.3f}  mean {mean:>8.3f}  (n={len(samples)})")
    return q(0.5)


def options() -> ort.SessionOptions:
    """One thread, sequential, every graph optimisation."""
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    return opts


def session(path: Path, opts: ort.SessionOptions | None = None) -> ort.InferenceSession:
    return ort.InferenceSession(str(path), opts or options(), providers=["CPUExecutionProvider"])


def wave(n_in: int, frames: int) -> np.ndarray:
    """`(1, n_in, frames)` smooth inputs, as the Rust bench feeds."""
    c = np.arange(n_in)[:, None]
    j = np.arange(frames)[None, :]
    return (0.5 + 0.3 * np.sin((c + j) * 0.05)).astype(np.float32)[None]


def ops(bundle_dir: Path, bundle: dict, frames: int = 304, runs: int = 200) -> None:
    """onnxruntime's profiler over `runs` runs per region: time per op kind, slowest first."""
    print(f"## onnxruntime time per op kind, {runs} runs at T={frames} (profiler)")
    for r in bundle["regions"]:
        opts = options()
        opts.enable_profiling = True
        opts.profile_file_prefix = f"/tmp/facedit-ort-{r['name']}"
        sess = session(bundle_dir / r["file"], opts)
        feed = {r["input_name"]: wave(len(r["inputs"]), frames)}
        for _ in range(runs):
            sess.run(None, feed)
        path = Path(sess.end_profiling())
        trace = json.loads(path.read_text())
        path.unlink()
        by_op: dict[str, float] = {}
        nodes: dict[str, set[str]] = {}
        for ev in trace:
            if ev.get("cat") == "Node" and ev["name"].endswith("_kernel_time"):
                op = ev["args"]["op_name"]
                by_op[op] = by_op.get(op, 0.0) + ev["dur"] / 1e3
                nodes.setdefault(op, set()).add(ev["name"])
        total = sum(by_op.values())
        print(f"{r['name']} T={frames}: {total / runs:.3f} ms per run in nodes")
        for op, ms in sorted(by_op.items(), key=lambda kv: -kv[1]):
            print(f"  {op:<28} {len(nodes[op]):>3} nodes {ms / runs:>8.3f} ms per run {100 * ms / total:>5.1f}%")


def main() -> None:
    root = Path(__file__).resolve().parents[2]
    args = [a for a in sys.argv[1:] if a != "--ops"]
    bundle_dir = Path(args[0]) if args else root / "models" / "default"
    bundle = json.loads((bundle_dir / "bundle.json").read_text())
    multiple = int(bundle.get("padding_multiple", MULTIPLE_DEFAULT))
    print(f"onnxruntime {ort.__version__}, bundle {bundle['name']} ({bundle.get('created', '')}), 1 thread")
    if "--ops" in sys.argv[1:]:
        ops(bundle_dir, bundle, int(os.environ.get("FACEDIT_OPS_FRAMES", "304")))
        return
    sessions = {r["name"]: (session(bundle_dir / r["file"]), r) for r in bundle["regions"]}
    for t in LENGTHS:
        padded = -(-t // multiple) * multiple  # the service pads to the multiple, as here
        total = 0.0
        feeds = []
        for name, (sess, r) in sessions.items():
            feed = {r["input_name"]: wave(len(r["inputs"]), padded)}
            feeds.append((sess, feed))
            total += bench(f"ort {name} T={t}", lambda: sess.run(None, feed), 0.7)
        print(f"{f'ort all {len(sessions)} regions T={t}':<52} median sum {total:.3f} ms")
        # The three regions back to back, timed as one call: what a whole-take request costs,
        # and less exposed to a noisy neighbour than a sum of medians taken at different times.
        bench(f"ort all {len(sessions)} regions T={t}, one pass", lambda: [s.run(None, f) for s, f in feeds], 1.5)


if __name__ == "__main__":
    main()
