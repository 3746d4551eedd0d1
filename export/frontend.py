"""The C kernel's decimating front end in numpy, bit for bit (float32, oldest sample first).

``flapinv_frontend_window`` and the streaming ring in ``c_src/flapinv_ring.c`` compute each
decimated row as ``acc = 0; acc += fir[m] * x[oldest + m]`` for m = 0 … taps−1 in float32
without fused multiply-adds (the kernel is built with ``-ffp-contract=off``). The same
sequence of IEEE float32 operations here gives the same bits, so the golden int8 model and
the C fp32/int8 paths can be fed identical model-rate windows. A front end with
``remove_mean`` then subtracts each channel's mean as ``flapinv_remove_window_mean`` does: the
rows summed in float32 in window order (row 0 first), divided by the row count, subtracted.
"""

from __future__ import annotations

import numpy as np

from flapinv.export.deploy_model import DeployedSeq2Seq


def decimate_windows(fir: np.ndarray, factor: int, raw: np.ndarray, reverse_input: bool) -> np.ndarray:
    """Raw windows [N, R, F] in model order → [N, (R − taps)/factor + 1, F] float32."""
    fir = np.asarray(fir, dtype=np.float32)
    raw = np.asarray(raw, dtype=np.float32)
    taps = fir.size
    rows = (raw.shape[1] - taps) // factor + 1
    starts = np.arange(rows) * factor
    acc = np.zeros((raw.shape[0], rows, raw.shape[2]), dtype=np.float32)
    for m in range(taps):
        offset = taps - 1 - m if reverse_input else m
        acc += fir[m] * raw[:, starts + offset, :]
    return acc


def remove_window_mean(windows: np.ndarray) -> np.ndarray:
    """Model-rate windows [N, H, F] less each channel's window mean (float32, C's order)."""
    acc = np.zeros((windows.shape[0], 1, windows.shape[2]), dtype=np.float32)
    for t in range(windows.shape[1]):
        acc[:, 0] += windows[:, t]
    return windows - acc / np.float32(windows.shape[1])


def model_windows(model: DeployedSeq2Seq, raw: np.ndarray, reverse_input: bool) -> np.ndarray:
    """What the C inference functions take for raw windows ``raw`` (a copy without decimation)."""
    fe = model.frontend
    if fe is None:
        return np.ascontiguousarray(raw, dtype=np.float32)
    windows = decimate_windows(fe.fir.numpy(), fe.factor, raw, reverse_input)
    return remove_window_mean(windows) if model.remove_mean else windows
