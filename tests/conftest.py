"""Shared fixtures: every device test runs on the CPU, and on CUDA too where a GPU is present."""

import subprocess
import sys

import numpy as np
import pytest
import warp as wp

wp.config.log_level = wp.LOG_WARNING

DEVICES = ["cpu"] + (["cuda:0"] if wp.is_cuda_available() else [])


@pytest.fixture(params=DEVICES)
def device(request):
    """A Warp device name: "cpu", and "cuda:0" where available."""
    return request.param


def _wind_gates(device, frames, variant="auto", **params):
    """Per frame, whether the wind acted, read back from a nearly spring-free cloth's velocity.

    Returns:
        ``(gates, sim)``: ``(frames,)`` bool, and the simulator, stepped one frame at a time.
    """
    from silkflame_warp import Cloth, FlameParams, Scene, Simulator

    wind = 20.0
    scene = Scene.grid(1, FlameParams(stiffness=1e-9, damping=0.0, buoyancy=0.0, wind=(0.0, 0.0, wind), mass=2.0,
                                      **params),
                       cloth=Cloth(width=2, height=2))
    sim = Simulator(scene, device=device, variant=variant)
    vz = []
    for _ in range(frames):
        sim.step()
        vz.append(sim.velocities()[0, 3, 2])
    dv = np.diff(np.concatenate([[0.0], vz])) / (wind / 2.0 * scene.frame_dt)
    np.testing.assert_allclose(dv, np.round(dv), atol=1e-3)  # each frame: wholly on or wholly off
    return np.round(dv).astype(bool), sim


@pytest.fixture
def wind_gates():
    """A function ``(device, frames, variant="auto", **params) -> (gates, sim)``: per frame, whether the
    wind acted on a nearly spring-free one-flame cloth, and the simulator it ran."""
    return _wind_gates


@pytest.fixture
def silkflame():
    """A function ``(cwd, *args)``: the ``silkflame`` command line with ``args``, run in a subprocess
    in folder ``cwd`` (outside the checkout), as a ``subprocess.CompletedProcess`` with text output."""

    def run(cwd, *args):
        return subprocess.run([sys.executable, "-m", "silkflame_warp", *args], cwd=cwd, capture_output=True,
                              text=True, timeout=300)

    return run


@pytest.fixture
def rng():
    """A fresh, seeded random generator."""
    return np.random.default_rng(12345)


@pytest.fixture
def usd_problems():
    """A function: every registered UsdValidation validator on a USD file, as (errors, warnings)."""
    pytest.importorskip("pxr")
    from pxr import Usd, UsdValidation

    def problems(path):
        context = UsdValidation.ValidationContext(UsdValidation.ValidationRegistry().GetOrLoadAllValidators())
        found = context.Validate(Usd.Stage.Open(str(path)))
        kinds = UsdValidation.ValidationErrorType
        return ([e.GetErrorAsString() for e in found if e.GetType() == kinds.Error],
                [e.GetErrorAsString() for e in found if e.GetType() == kinds.Warn])

    return problems


@pytest.fixture
def usd_flames():
    """A function: the flames of an exported stage, found by traversal, as ``[(mesh, light)]``.

    A flame is a ``UsdGeom.Mesh`` with the ``silkflame:texture`` primvar, in file order; its light
    is the ``UsdLux.SphereLight`` beside it named like it plus ``_light`` (None without lights).
    """
    pytest.importorskip("pxr")
    from pxr import UsdGeom, UsdLux

    def flames(stage):
        found = []
        for prim in stage.Traverse():
            mesh = UsdGeom.Mesh(prim)
            if mesh and UsdGeom.PrimvarsAPI(prim).HasPrimvar("silkflame:texture"):
                light = UsdLux.SphereLight(prim.GetParent().GetChild(f"{prim.GetName()}_light"))
                found.append((mesh, light if light else None))
        return found

    return flames


def _usd_values(path, times=None) -> dict:
    """Every prim's type and every attribute's value at every time code (or at ``times``) of a USD file;
    asset paths as the bytes of their files (in a package too)."""
    from pxr import Ar, Sdf, Usd

    stage = Usd.Stage.Open(str(path))
    if times is None:
        times = range(int(stage.GetStartTimeCode()), int(stage.GetEndTimeCode()) + 1)
    out = {"meta": (stage.GetMetadata("upAxis"), stage.GetMetadata("metersPerUnit"), stage.GetTimeCodesPerSecond(),
                    stage.GetStartTimeCode(), stage.GetEndTimeCode(), stage.GetDefaultPrim().GetPath()),
           "prims": [], "values": {}}
    for prim in stage.Traverse():
        out["prims"].append((str(prim.GetPath()), str(prim.GetTypeName())))
        for rel in prim.GetRelationships():
            out["values"][str(rel.GetPath())] = [str(t) for t in rel.GetTargets()]
        for attr in prim.GetAttributes():
            for t in (times if attr.GetNumTimeSamples() else [Usd.TimeCode.Default()]):
                value = attr.Get(t)
                if isinstance(value, Sdf.AssetPath):  # a file, or a file in a package (.usdz)
                    value = bytes(Ar.GetResolver().OpenAsset(Ar.ResolvedPath(value.resolvedPath)).GetBuffer())
                elif hasattr(value, "__len__") and not isinstance(value, str):
                    value = np.array(value).tobytes()
                else:
                    value = repr(value)
                out["values"][(str(attr.GetPath()), str(t))] = value
    return out


@pytest.fixture
def same_usd():
    """A function ``(path, reference, times=None)``: the two USD files read back alike: the same stage
    metadata, prims (paths and types, in order), relationships, and every attribute's value (points bit for
    bit) at every time code, or at ``times``, where it is sampled, else its default; asset paths by their
    files' bytes."""
    pytest.importorskip("pxr")

    def same(path, reference, times=None):
        a, b = _usd_values(path, times), _usd_values(reference, times)
        assert a["meta"] == b["meta"]
        assert a["prims"] == b["prims"]  # the same prim paths and types, in the same order
        assert a["values"].keys() == b["values"].keys()
        different = [k for k in b["values"] if a["values"][k] != b["values"][k]]
        assert not different, different[:5]

    return same
