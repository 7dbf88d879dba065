"""Property fuzz of the API's inputs: every value either works or is refused naming its field."""

import numpy as np
import pytest

from silkflame_warp import Cloth, FlameParams, ParamError, Scene, SimulationError, Simulator
from silkflame_warp.core.params import VECTOR_FIELDS

pytest.importorskip("hypothesis")

from hypothesis import HealthCheck, assume, given, settings  # noqa: E402 - after the skip above
from hypothesis import strategies as st  # noqa: E402 - after the skip above

SCALARS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True), st.integers(-2**70, 2**70), st.integers(-2**1100, 2**1100),
    st.booleans(), st.none(),
    st.text(max_size=4), st.sampled_from(["100", "1e3", "nan", "-1", " 2 "]),
    st.floats(-1e6, 1e6).map(np.float32), st.integers(-1000, 1000).map(np.int64), st.just(np.bool_(True)),
    st.just(object()), st.just(1 + 2j), st.just({"min": 0.0, "max": 1.0}),
)
VALUES = st.one_of(SCALARS, st.lists(SCALARS, max_size=4), st.lists(st.lists(SCALARS, max_size=3), max_size=3),
                   st.lists(st.floats(-1e3, 1e3), min_size=3, max_size=3))
FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
N = 2


def _names_field(error: Exception, field: str) -> bool:
    return field in str(error)


@FUZZ
@given(field=st.sampled_from(FlameParams.field_names()), value=VALUES)
def test_fuzz_flame_params(field, value):
    try:
        resolved = FlameParams(**{field: value}).resolve(N, Cloth())
    except (ParamError, TypeError) as e:
        assert _names_field(e, field), e
        return
    arr = resolved[field]
    assert arr.dtype == np.float64 and arr.shape == ((N, 3) if field in VECTOR_FIELDS else (N,))
    assert np.isfinite(arr).all() and (np.abs(arr) <= np.finfo(np.float32).max).all()


SCENE_FIELDS = ["offsets", "frame_dt", "substeps", "frames", "seed", "textures", "textured", "sequencing", "heat",
                "lights", "light_intensity", "ground", "colliders"]


@FUZZ
@given(field=st.sampled_from(SCENE_FIELDS), value=VALUES)
def test_fuzz_scene(field, value):
    kwargs = {"offsets": [[0.0, 0.0, 0.0], [12.0, 0.0, 0.0]], field: value}
    try:
        scene = Scene(**kwargs)
    except (ParamError, TypeError) as e:
        assert _names_field(e, field), e
        return
    assert scene.offsets.shape[1] == 3 and np.isfinite(scene.offsets).all()
    assert 0 < scene.frame_dt < np.inf and scene.substeps >= 1 and scene.frames >= 1 and scene.seed >= 0


@pytest.fixture(scope="module")
def fuzz_sim():
    return Simulator(Scene.grid(N), device="cpu", variant="reference")


@FUZZ
@given(field=st.sampled_from(FlameParams.field_names() + ("nonsense",)), value=VALUES)
def test_fuzz_set_params(fuzz_sim, field, value):
    before = fuzz_sim.params
    try:
        fuzz_sim.set_params(**{field: value})
    except (ParamError, TypeError) as e:
        assert _names_field(e, field), e
        for name in FlameParams.field_names():
            np.testing.assert_array_equal(getattr(fuzz_sim.params, name), getattr(before, name))
        return
    fuzz_sim.reset()
    try:
        fuzz_sim.step(2)
    except SimulationError:  # huge forces may blow a flame up: said, never silent
        pass
    else:
        assert np.isfinite(fuzz_sim.positions()).all()
    fuzz_sim.set_params(**{name: getattr(FlameParams(), name) for name in FlameParams.field_names()})


@FUZZ
@given(field=st.sampled_from(["n_flames", "separation", "width", "height", "spacing", "shear", "flexion"]),
       value=VALUES)
def test_fuzz_grid_and_cloth(field, value):
    if field in ("n_flames", "width", "height") and isinstance(value, (int, np.integer)):
        assume(not 1000 < value < 10**12)  # valid, or refused only by the free memory, and slow to build
    try:
        if field in ("n_flames", "separation"):
            scene = Scene.grid(**{"n_flames": 4, field: value})
        else:
            scene = Scene.grid(2, cloth=Cloth(**{field: value}))
    except (ParamError, TypeError) as e:
        assert _names_field(e, {"n_flames": "flames"}.get(field, field)), e
        return
    assert np.isfinite(scene.offsets).all() and scene.cloth.n_points >= 4
