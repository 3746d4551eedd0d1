"""The flapinv MAVLink 2 dialect (``flapinv.xml`` including ``common.xml``), generated on first use.

pymavlink's mavgen turns ``flapinv.xml`` (next to this module) plus the ``common.xml``,
``standard.xml`` and ``minimal.xml`` that pymavlink ships into a Python module, written once into
``<cache>/mavlink/flapinv-<hash>.py`` (hash of the XML and the pymavlink version; temp file, then
rename, so concurrent first imports are safe). The module is imported with importlib and
registered as ``pymavlink.dialects.v20.flapinv`` so ``mavutil`` connections can use
``dialect="flapinv"``. MAVLink 2 only: ``MAVLINK20=1`` is set before ``mavutil`` is imported.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import io
import os
import shutil
import sys
import tempfile
from functools import lru_cache
from pathlib import Path
from types import ModuleType

os.environ["MAVLINK20"] = "1"

import pymavlink
import pymavlink.dialects.v20 as _v20

from flapinv.atomic import atomic_path
from flapinv.data.cache import cache_dir

DIALECT = "flapinv"
XML = Path(__file__).with_name("flapinv.xml")
INCLUDES = ("common.xml", "standard.xml", "minimal.xml")


def _key() -> str:
    h = hashlib.sha256(XML.read_bytes())
    h.update(getattr(pymavlink, "__version__", "").encode())
    for name in INCLUDES:
        h.update((Path(_v20.__file__).parent / name).read_bytes())
    return h.hexdigest()[:16]


def generate(out: Path) -> Path:
    """Run mavgen (Python 3, wire protocol 2.0, XML validated) on the dialect; write ``out``."""
    from pymavlink.generator import mavgen

    with tempfile.TemporaryDirectory(prefix="flapinv-mavgen-") as tmp:
        src = Path(tmp)
        shutil.copy(XML, src / XML.name)
        for name in INCLUDES:
            shutil.copy(Path(_v20.__file__).parent / name, src / name)
        gen = src / "out" / f"{DIALECT}.py"
        gen.parent.mkdir()
        opts = mavgen.Opts(str(gen), wire_protocol="2.0", language="Python3", validate=True)
        chatter = io.StringIO()
        with contextlib.redirect_stdout(chatter):
            ok = mavgen.mavgen(opts, [str(src / XML.name)])
        if not ok:
            raise RuntimeError(f"mavgen failed on {XML}: {chatter.getvalue().strip()[-500:]}")
        with atomic_path(out) as tmp_out:
            shutil.copy(gen, tmp_out)
    return out


@lru_cache(maxsize=1)
def load() -> ModuleType:
    """The generated dialect module (generated on first call), registered with pymavlink."""
    path = cache_dir() / "mavlink" / f"{DIALECT}-{_key()}.py"
    if not path.exists():
        generate(path)
    name = f"pymavlink.dialects.v20.{DIALECT}"
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    setattr(_v20, DIALECT, module)
    return module


def mavlink(source_system: int, source_component: int) -> object:
    """A MAVLink 2 packer/parser of the dialect with robust parsing (bad frames come back as
    ``BAD_DATA`` messages instead of exceptions) and no file attached."""
    mod = load()
    mav = mod.MAVLink(None, srcSystem=source_system, srcComponent=source_component)
    mav.robust_parsing = True
    return mav
