"""What the Adaptive Spectrum Layer could exploit in bench-air: where the force power lies.

The ASL re-weights the rfft bins of each 512-sample window (bin spacing fs/512 ≈ 9.8 Hz at
5 kHz) below its cut-off (210 Hz in the paper's configuration) with learned, input-gated weights:
a per-window adaptive linear filter. It can help where the useful signal and the disturbances sit in
different bins that change from window to window. This script measures, over every bench-air
event, how the load-cell power of a window splits between the first three wingbeat harmonics
(≤ 3·f, f = 5–20 Hz), the rest below the cut-off and above it (rfft of the de-meaned window, no
taper, as the layer takes it), and the simulated 50 Hz mains hum against the force RMS; and plots
the mean spectrum.

    python benchmarks/force_spectrum.py [--windows-per-event 8] [--out benchmarks/results/bench-air-force-spectrum.png]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from flapinv.data.sources import open_dataset

WINDOW = 512
CUTOFF_HZ = 210.0
HUM_HZ = 50.0


def window_spectra(forces: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """|rfft|² of each de-meaned window [n, bins, channels]."""
    w = np.stack([forces[s : s + WINDOW] for s in starts])
    w = w - w.mean(axis=1, keepdims=True)
    return np.abs(np.fft.rfft(w, axis=1)) ** 2


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--windows-per-event", type=int, default=8)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/bench-air-force-spectrum.png"))
    args = ap.parse_args()
    ds = open_dataset("bench-air")
    freqs = np.fft.rfftfreq(WINDOW, 1.0 / ds.fs)
    share: dict[str, list[float]] = {"<= 3 f (harmonics 1-3)": [], "3 f .. cut-off": [], "above cut-off": []}
    hum_ratio = []
    mean_psd = np.zeros((freqs.size, ds.n_force_channels))
    count = 0
    for ev in ds.events:
        n = ev.forces.shape[0]
        if n < WINDOW:
            continue
        starts = np.linspace(0, n - WINDOW, args.windows_per_event).astype(int)
        p = window_spectra(ev.forces, starts)
        mean_psd += p.sum(axis=0)
        count += p.shape[0]
        f0 = float(ev.params["freq_hz"])
        low = (freqs > 0) & (freqs <= 3 * f0 + ds.fs / WINDOW / 2)
        total = p[:, freqs > 0].sum(axis=(1, 2))
        for name, mask in zip(share, (low, (freqs <= CUTOFF_HZ) & (freqs > 0) & ~low, freqs > CUTOFF_HZ), strict=True):
            share[name].extend(p[:, mask].sum(axis=(1, 2)) / total)
        rms = float(np.sqrt(np.mean((ev.forces - ev.forces.mean(axis=0)) ** 2)))
        hum_ratio.append(float(np.mean(ev.params["hum"])) / np.sqrt(2) / rms)
    print(
        f"bench-air: {count} windows of {WINDOW} samples from {len(ds.events)} events, bin spacing "
        f"{ds.fs / WINDOW:.2f} Hz, ASL cut-off {CUTOFF_HZ:g} Hz"
    )
    print(f"{'band':<22} {'median share':>12} {'p10':>8} {'p90':>8}")
    for name, values in share.items():
        v = np.asarray(values)
        print(f"{name:<22} {np.median(v):>12.4f} {np.percentile(v, 10):>8.4f} {np.percentile(v, 90):>8.4f}")
    print(f"50 Hz hum RMS / force RMS per event: median {np.median(hum_ratio):.4f}, max {np.max(hum_ratio):.4f}")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for c, name in enumerate(ds.force_channels):
        ax.semilogy(freqs, mean_psd[:, c] / count, label=name)
    ax.axvline(CUTOFF_HZ, color="k", ls="--", lw=1, label=f"ASL cut-off {CUTOFF_HZ:g} Hz")
    ax.set_xlim(0, 1000)
    ax.set_ylim(bottom=float(mean_psd[1:].min()) / count / 3)
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("mean |rfft|² of a window [N²]")
    ax.set_title("bench-air load cells: mean window spectrum")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=130)
    print(f"figure: {args.out}")
    print(f"reproduce: python {Path(sys.argv[0]).as_posix()} --windows-per-event {args.windows_per_event}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
