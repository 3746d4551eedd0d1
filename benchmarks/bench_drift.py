"""Load-cell drift sensitivity of the learned inverse: the raw decoded stroke amplitude on the
steady template of the middle grid amplitude (45° for the default envelope), with a drift added
to all four cells over the force window: a +2 mN and a −2 mN ramp (0 at the window's oldest sample)
and a +2 mN step. Prints the shift of Φ̂ per model (degrees; uncalibrated, so the model's own
answer). bench-air's drift draws are 1–5 mN per cell over an event.

    python benchmarks/bench_drift.py RUN_DIR|EXPORT [...]
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from flapinv.controller.inverse import open_model
from flapinv.controller.sim.characterize import swept_chain

DRIFT_N = 2e-3


def shifts(path: str) -> tuple[float, dict[str, float]]:
    """Raw Φ̂ (deg) of the middle template and its shift under each drift (deg)."""
    model = open_model(path)
    model.load()
    policy = swept_chain("pair", "learned", model).policy
    lifts = policy.windows.characterization.lifts
    base = policy.phase_windows(np.array([lifts[len(lifts) // 2]]), 0.0)
    ramp = np.linspace(0.0, DRIFT_N, base.shape[1], dtype=np.float32)[None, :, None]
    cases = {"+2 mN ramp": base + ramp, "−2 mN ramp": base - ramp, "+2 mN step": base + np.float32(DRIFT_N)}

    def amp(w: np.ndarray) -> float:
        pred = np.asarray(model.predict(w), dtype=np.float64).reshape(1, len(policy.phases), 3)
        return float(np.degrees(policy.decode(pred)[0][0]))

    ref = amp(base)
    return ref, {name: amp(w) - ref for name, w in cases.items()}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("models", nargs="+")
    args = ap.parse_args()
    for path in args.models:
        ref, d = shifts(path)
        print(f"{path}: raw Φ̂ {ref:.2f}°; " + ", ".join(f"{k} {v:+.2f}°" for k, v in d.items()))
    print("command: python benchmarks/bench_drift.py " + " ".join(sys.argv[1:]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
