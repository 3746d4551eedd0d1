"""flapinv.export: trained run directory → deployable artifacts whose numbers are proven to match.

Stages (one module each): :mod:`source` (read the run), :mod:`deploy_model` (plain-op form),
:mod:`onnx_export` (ONNX fp32), :mod:`quantize` (onnxruntime int8 QDQ), :mod:`calibrate` and
:mod:`int8_model` (integer parameters of the C kernel), :mod:`golden` (numpy reference of the
integer arithmetic), :mod:`c_emitter` / ``c_src/`` (C arrays and kernel), :mod:`c_harness`
(compile and run the C), :mod:`parity` / :mod:`budget` / :mod:`report`, :mod:`pipeline` and
:mod:`cli` (the ``flapinv-export`` command).
"""

from flapinv.export.pipeline import ExportOptions, export_run

__all__ = ["ExportOptions", "export_run"]
