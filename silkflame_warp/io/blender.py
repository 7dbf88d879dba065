"""Opening an exported USD file in Blender, with what Blender's USD importer does not read.

Blender (4.5 LTS) imports the flames' animated meshes, UVs, textures with alpha, the sequencing
atlas cell (a time-sampled ``primvars:st``), lights that follow the flames, and the time-sampled
translate and orient of flames whose bases move or turn (each object gets a Transform Cache
constraint that reads them, so the flames are carried and turned as in the USD). It does not read
the stage's frame rate, a light's intensity and colour after time 0, or a material that
multiplies a texture by a primvar. :func:`import_into_blender` (the ``silkflame blender-import``
command) reads those from the USD file here, runs Blender on the packaged script
:mod:`silkflame_warp.io.blender_scene` to import the file and add them, and saves a .blend file.

Blender is found, in this order: the ``blender`` argument (``--blender``), the
:data:`BLENDER_ENV` environment variable, this Python if it has the ``bpy`` module (the
``[dcc]`` extra, Python 3.11), and a ``blender`` program on ``PATH``. Each may name a ``blender``
executable or a Python interpreter that has ``bpy``; Blender always runs in its own process.
"""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from ..core.params import ParamError
from .publish import USD_SUFFIXES, atomic_path

__all__ = ["BLENDER_ENV", "SCRIPT", "blender_command", "blender_keys", "find_blender", "import_into_blender"]

BLENDER_ENV = "SILKFLAME_BLENDER"
"""Environment variable naming the Blender to run: a ``blender`` executable or a Python with ``bpy``."""
SCRIPT = Path(__file__).with_name("blender_scene.py")
"""The script that runs inside Blender (:mod:`silkflame_warp.io.blender_scene`)."""
_INSTALL = ("install Blender 4.5, or in a Python 3.11 environment pip install 'silkflame-warp[dcc]' "
            "(from a checkout: pip install '.[dcc]')")


def find_blender(blender: str | os.PathLike | None = None) -> str | None:
    """The Blender to run (see the module docstring), or None when there is none.

    Raises:
        ParamError: ``blender`` or :data:`BLENDER_ENV` names a program that does not exist.
    """
    for value, what in ((blender, "--blender"), (os.environ.get(BLENDER_ENV), BLENDER_ENV)):
        if value:
            found = shutil.which(str(value))
            if found is None:
                raise ParamError(f"{what} {str(value)!r}: no such program; name a blender executable or a "
                                 "Python that has the bpy module")
            return found
    if importlib.util.find_spec("bpy") is not None:
        return sys.executable
    return shutil.which("blender")


def blender_command(blender: str, *args: str) -> list[str]:
    """The command line that runs :data:`SCRIPT` with ``args`` in ``blender`` (an executable or a Python)."""
    if "python" in Path(blender).name.lower():
        return [blender, str(SCRIPT), "--", *args]
    return [blender, "-b", "--factory-startup", "--python-exit-code", "1", "--python", str(SCRIPT), "--", *args]


def blender_keys(path: str | os.PathLike) -> dict:
    """What Blender's importer leaves out of the USD file at ``path``, as the keys :data:`SCRIPT` applies.

    Returns:
        ``{"fps": frames per second, "lights": {light prim name: {"frames", "intensity", "color"}}}``,
        one key per time code from the stage's start to its end, for every ``UsdLux.SphereLight``.

    Raises:
        ParamError: The file does not exist or is not a USD file.
    """
    from pxr import Usd, UsdLux

    path = _check_usd(path)
    stage = Usd.Stage.Open(str(path))
    frames = list(range(int(stage.GetStartTimeCode()), int(stage.GetEndTimeCode()) + 1))
    lights = {}
    for prim in stage.Traverse():
        light = UsdLux.SphereLight(prim)
        if light:
            intensity, colour = light.GetIntensityAttr(), light.GetColorAttr()
            lights[prim.GetName()] = {"frames": frames,
                                      "intensity": [float(intensity.Get(f)) for f in frames],
                                      "color": [list(map(float, colour.Get(f))) for f in frames]}
    return {"fps": stage.GetFramesPerSecond(), "lights": lights}


def import_into_blender(path: str | os.PathLike, out: str | os.PathLike | None = None,
                        blender: str | os.PathLike | None = None, timeout: float | None = None) -> Path:
    """Import the USD file at ``path`` into a new Blender scene, add what the importer leaves out, save it.

    Args:
        path: An exported .usda, .usdc, .usd or .usdz file.
        out: The .blend file to write; default: ``path`` with its suffix replaced by ``.blend``.
            It appears only once Blender has saved it completely.
        blender: The Blender to run (see the module docstring).
        timeout: Seconds to let Blender run, or None for no limit.

    Returns:
        The .blend file written.

    Raises:
        ParamError: A bad path, no Blender found, or Blender failed (its last line of output).
    """
    path = _check_usd(path)
    out = Path(out) if out is not None else path.with_suffix(".blend")
    if out.suffix != ".blend":
        raise ParamError(f"--out {str(out)!r}: must end in .blend")
    exe = find_blender(blender)
    if exe is None:
        raise ParamError(f"blender-import: no Blender found: pass --blender or set {BLENDER_ENV}, or {_INSTALL}")
    keys = blender_keys(path)
    with tempfile.TemporaryDirectory(prefix="silkflame-blender.") as tmp, atomic_path(out) as staged:
        keys_path = Path(tmp) / "keys.json"
        keys_path.write_text(json.dumps(keys))
        staged.unlink()  # Blender writes it anew (and would keep a .blend1 backup of an existing file)
        try:
            done = subprocess.run(blender_command(exe, str(path.resolve()), str(keys_path), str(staged.resolve())),
                                  capture_output=True, text=True, timeout=timeout)
        except subprocess.TimeoutExpired:
            raise ParamError(f"blender-import: {exe} ran longer than {timeout:g} s") from None
        if done.returncode != 0 or not staged.is_file():
            lines = [line for line in (done.stderr + done.stdout).splitlines() if line.strip()]
            raise ParamError(f"blender-import: {exe} failed (exit {done.returncode}): "
                             f"{lines[-1] if lines else 'no output'}")
    return out


def _check_usd(path: str | os.PathLike) -> Path:
    path = Path(path)
    if path.suffix not in USD_SUFFIXES:
        raise ParamError(f"USD file {str(path)!r}: suffix must be one of {', '.join(USD_SUFFIXES)}")
    if not path.is_file():
        raise ParamError(f"USD file {str(path)!r}: no such file")
    return path
