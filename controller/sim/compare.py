"""The comparison table of several closed-loop runs (Markdown), with the command that made it."""

from __future__ import annotations

from typing import Any


def _fmt(value: Any, spec: str = ".3g") -> str:
    return "–" if value is None else format(value, spec)


def comparison_markdown(runs: list[dict[str, Any]], command: str, note: str = "") -> str:
    """One row per run (metrics dicts of :func:`flapinv.controller.sim.simulate.run`)."""
    lines = [
        "# Closed-loop comparison: learned inverse model vs baselines",
        "",
        f"Command: `{command}`",
        "",
    ]
    if note:
        lines += [note, ""]
    first = runs[0]
    lines += [
        f"Vehicle `{first['vehicle']}`, flapping {first['flap_hz']:g} Hz, seed {first['seed']}, "
        f"wing spread {first['options']['wing_spread']:g}; lift envelope "
        f"{first['envelope']['lift_mN'][0]:.2f}–{first['envelope']['lift_mN'][1]:.2f} mN per wing. "
        "Wrench error = ‖(achieved − commanded)/scale‖ / ‖commanded/scale‖ over wingbeats (plant means); "
        "attitude RMS over the time series (with the wingbeat ripple) and of the wingbeat means; "
        "settling within 10 % of the step; speed = simulated / wall seconds of the loop.",
        "",
        "| scenario | controller | wrench error | thrust err (norm.) | attitude RMS [deg] | wingbeat-mean RMS "
        "[deg] (r/p/y) | max error [deg] | settling [s] | saturated [s] | alloc p50/p99 [µs] | alloc "
        "fallbacks | policy NaN fallbacks | stroke MAE model vs plant [deg] | × real time |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for m in runs:
        a = m["attitude"]
        wm = a["wingbeat_mean_rms_deg"]
        pol = m["policy"]
        mae = pol.get("predicted_vs_plant_mae_deg", {}).get("stroke")
        al = m["allocation"]
        lines.append(
            f"| {m['scenario']} | {m['controller']} | {_fmt(m['wrench']['tracking_error'])} | "
            f"{_fmt(m['wrench']['axes']['thrust']['normalised'])} | {a['angle_rms_deg']:.2f} | "
            f"{wm['roll']:.2f} / {wm['pitch']:.2f} / {wm['yaw']:.2f} | {a['angle_max_deg']:.1f} | "
            f"{_fmt(m['settling_time_s'], '.2f')} | {m['saturation']['seconds']:.2f} | "
            f"{_fmt(al['solve_us_p50'], '.0f')} / {_fmt(al['solve_us_p99'], '.0f')} | {al['fallbacks']} | "
            f"{pol['nan_fallbacks']} | {_fmt(mae, '.2f')} | {m['speed']['x_real_time']:.1f} |"
        )
    return "\n".join(lines) + "\n"
