"""Which predicted angle makes the force round trip's error: each angle replayed alone.

For a run trained on simulated bench-air data, the test events' predicted kinematics are played back
through each event's physics (:mod:`flapinv.train.round_trip`) as ``flapinv evaluate --round-trip``
does, and again with only one angle (or two) predicted and the others the measured ones. Prints the
mean over events of the force error (share of the wingbeat-mean force) and the lift error per mix;
the row with every angle measured is the control: it must be exactly zero.

The metric's floor: the replay's reference is the *measured* angles, which carry the simulated
camera's white noise (each event's ``angle_noise`` σ). A perfect model answers the noise-free
angles, which differ from the measured ones by one draw of that noise; the rows "measured + camera
noise" (one more seeded draw of σ, and of σ/2) show what such an answer scores.

    python benchmarks/bench_round_trip_angles.py RUN_DIR [...]
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

MIXES = {
    "all predicted": (1, 1, 1),
    "stroke φ only": (1, 0, 0),
    "elevation θ only": (0, 1, 0),
    "pitch ψ only": (0, 0, 1),
    "φ and θ": (1, 1, 0),
    "none (control)": (0, 0, 0),
}
NOISE_FLOORS = {"measured + camera noise σ": 1.0, "measured + noise σ/2": 0.5}
"""Rows that replay the measured angles plus white noise of this share of the event's camera σ."""


def attribution(run: str) -> dict[str, tuple[float, float]]:
    """Mix name → (mean force error, mean lift error mN) over the run's test events."""
    from flapinv.data.sources import open_dataset
    from flapinv.train import round_trip as rt
    from flapinv.train.evaluate import predict_event
    from flapinv.train.open_run import open_run

    loaded = open_run(run)
    ds = open_dataset(loaded.cfg.dataset, seed=loaded.cfg.data_seed)
    rig = rt.dataset_rig(ds)
    trips: dict[str, list[dict[str, float]]] = {name: [] for name in (*MIXES, *NOISE_FLOORS)}
    for i in loaded.data["split"]["test"]:
        times, pred, true = predict_event(loaded, ds, i, loaded.cfg.eval_stride)
        if len(times) == 0:
            continue
        params = ds.events[i].params or {}
        mixes = {name: np.where(np.array(mask, bool)[None, None, :], pred, true) for name, mask in MIXES.items()}
        noise = np.random.default_rng(int(i)).standard_normal(true.shape) * float(params.get("angle_noise", 0.0))
        mixes.update({name: true + share * noise for name, share in NOISE_FLOORS.items()})
        for name, mix in mixes.items():
            trip = rt.event_round_trip(times, mix, true, ds.fs, params, rig)
            if trip is not None:
                trips[name].append(trip)
    return {
        name: (float(np.mean([t["force_error_rel"] for t in v])), float(np.mean([t["lift_error_mN"] for t in v])))
        for name, v in trips.items()
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+")
    args = ap.parse_args()
    for run in args.runs:
        rows = attribution(run)
        print(f"{run}:")
        for name, (force, lift) in rows.items():
            print(f"  {name:<26} force error {100 * force:5.1f} %   lift error {lift:.3f} mN")
        if rows["none (control)"] != (0.0, 0.0):
            print("  control is not zero: the replay does not reproduce the measured loads")
            return 1
    print("command: python benchmarks/bench_round_trip_angles.py " + " ".join(sys.argv[1:]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
