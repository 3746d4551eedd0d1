"""``flapinv demo``: the whole toolchain end to end on the embedded default data, with one report.

:mod:`stages` (cached subprocess stages), :mod:`pipeline` (the stages and their outputs),
:mod:`report` (Markdown + self-contained HTML), :mod:`cli`.
"""
