"""flapinv.export: trained run directory → deployable artifacts whose numbers are proven to match.

Stages (one module each): :mod:`source` (read the run), :mod:`deploy_model` (plain-op form),
:mod:`onnx_export` (ONNX fp32), :mod:`quantize` (onnxruntime int8 QDQ), :mod:`calibrate` and
:mod:`int8_model` (integer parameters of the C kernel), :mod:`golden` (numpy reference of the
integer arithmetic), :mod:`c_emitter` / ``c_src/`` (C arrays and kernel), :mod:`c_harness`
(compile and run the C), :mod:`parity` / :mod:`budget` / :mod:`report`, :mod:`pipeline` and
:mod:`cli` (the ``flapinv-export`` command).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from flapinv.export.pipeline import ExportOptions, export_run

__all__ = ["ExportOptions", "export_run"]


def __getattr__(name: str) -> Any:
    """``ExportOptions`` and ``export_run`` on first use: importing one stage (``flapinv.export.golden``,
    the cost model, …) does not load torch, onnx and onnxruntime for the whole pipeline."""
    if name in __all__:
        from flapinv.export import pipeline

        return getattr(pipeline, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
