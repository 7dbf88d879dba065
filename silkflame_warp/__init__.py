"""silkflame_warp: real-time mass-spring "silk torch" flames in NVIDIA Warp, exported to USD.

Units are metres, seconds, kilograms and newtons; Y is up.

Example:
    >>> import silkflame_warp as sf
    >>> sim = sf.Simulator(sf.Scene.grid(9, sf.FlameParams(buoyancy=5.0)), device="cpu")
    >>> sim.step(100)
    >>> sim.positions().shape
    (9, 100, 3)
"""

# The public names are imported on first use (PEP 562), so that importing the package, or the
# command line, stays fast and the command line's signal handling covers the heavy imports too.
_LAZY = {
    "Cloth": "core.params",
    "Collider": "core.params",
    "Curve": "core.params",
    "FlameParams": "core.params",
    "Motion": "core.params",
    "ParamError": "core.params",
    "Scene": "core.scene",
    "builtin_scenes": "core.scene",
    "load_scene": "io.layout",
    "Topology": "core.topology",
    "Look": "core.look",
    "NumpySimulator": "sim.oracle",
    "SimulationError": "sim.simulator",
    "Simulator": "sim.simulator",
    "resolve_device": "sim.simulator",
    "Camera": "render.camera",
    "Renderer": "render.renderer",
    "OutputError": "io.publish",
    "NpzWriter": "io.npz",
    "UsdWriter": "io.usd",
    "SimulatorRenderer": "pipeline.sim_render",
    "Flipbook": "pipeline.flipbook",
    "bake_flipbook": "pipeline.flipbook",
    "read_flipbook": "pipeline.flipbook",
}


def __getattr__(name: str):
    if name == "__version__":
        from importlib.metadata import PackageNotFoundError, version

        try:
            value = version("silkflame-warp")
        except PackageNotFoundError:  # running from a source tree that was never installed
            value = "0.0.0"
    elif name == "farm":  # a submodule; it imports Ray only when used
        import importlib

        value = importlib.import_module(".pipeline.farm", __name__)
    elif name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})


__all__ = [
    "Camera",
    "Cloth",
    "Collider",
    "Curve",
    "FlameParams",
    "Flipbook",
    "Look",
    "Motion",
    "NpzWriter",
    "NumpySimulator",
    "OutputError",
    "ParamError",
    "Renderer",
    "Scene",
    "SimulationError",
    "Simulator",
    "SimulatorRenderer",
    "Topology",
    "UsdWriter",
    "__version__",
    "bake_flipbook",
    "builtin_scenes",
    "farm",
    "load_scene",
    "read_flipbook",
    "resolve_device",
]
