"""Time onnxruntime on the bundle's region networks with the shapes the Rust bench uses.

Single-threaded (intra/inter op threads = 1) so that it compares with tract on one core:
    taskset -c 0 /root/.cache/facedit/venv/bin/python service/benches/ort_compare.py [bundle_dir]
Prints the same statistics as `benches/pipeline.rs` (median, p10, p90, mean in ms).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
import onnxruntime as ort

LENGTHS = (64, 128, 202, 512, 1024)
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


def session(path: Path) -> ort.InferenceSession:
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    return ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])


def main() -> None:
    root = Path(__file__).resolve().parents[2]
    bundle_dir = Path(sys.argv[1]) if len(sys.argv) > 1 else root / "models" / "default"
    bundle = json.loads((bundle_dir / "bundle.json").read_text())
    multiple = int(bundle.get("padding_multiple", MULTIPLE_DEFAULT))
    print(f"onnxruntime {ort.__version__}, bundle {bundle['name']} ({bundle.get('created', '')}), 1 thread")
    sessions = {r["name"]: (session(bundle_dir / r["file"]), r) for r in bundle["regions"]}
    for t in LENGTHS:
        padded = -(-t // multiple) * multiple  # the service pads to the multiple, as here
        total = 0.0
        feeds = []
        for name, (sess, r) in sessions.items():
            n_in = len(r["inputs"])
            c = np.arange(n_in)[:, None]
            j = np.arange(padded)[None, :]
            x = (0.5 + 0.3 * np.sin((c + j) * 0.05)).astype(np.float32)[None]
            feed = {r["input_name"]: x}
            feeds.append((sess, feed))
            total += bench(f"ort {name} T={t}", lambda: sess.run(None, feed), 0.7)
        print(f"{f'ort all {len(sessions)} regions T={t}':<52} median sum {total:.3f} ms")
        # The three regions back to back, timed as one call: what a whole-take request costs,
        # and less exposed to a noisy neighbour than a sum of medians taken at different times.
        bench(f"ort all {len(sessions)} regions T={t}, one pass", lambda: [s.run(None, f) for s, f in feeds], 1.5)


if __name__ == "__main__":
    main()
