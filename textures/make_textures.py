"""Generate the flame textures ``flame_0.png`` ... ``flame_7.png`` and ``cloth.png``.

Run ``python textures/make_textures.py`` to write the PNGs beside this script, or add ``--check``
to regenerate them in memory and exit non-zero, naming the file, if a committed PNG's pixels
differ. Only numpy and imageio are used; every random number comes from a generator seeded with
the texture's index, so the output is the same on every run.

Method, per flame (image 256 wide x 512 tall, row 0 is the tip, the last row the base):

1. A *heat* field in [0, 1] is built from one or more "tongues". A tongue has a centre line
   ``x = x0 + lean * s**1.5 + sway * sin(2 pi (freq * s + phase))`` and a half-width that rises
   quickly above the base and tapers to nothing at its height, where ``s`` is the height along the
   tongue. Its heat is ``1 - (distance / half-width)**2`` times a vertical profile that peaks a
   little above the base; tongues are combined with ``max``.
2. The field is sampled through a domain warp: x and y are displaced by fractal value noise
   (fbm), more strongly higher up, so the outline wavers like a real flame.
3. Vertically stretched fbm is subtracted, growing with height, which erodes the upper part into
   licks and the occasional detached wisp; finer fbm roughens the whole body.
4. Heat is mapped through a colour ramp (dark red, red, orange, yellow, yellow-white) and through
   a smoothstep to alpha, so the hot core near the base is opaque and bright.
5. A window forces alpha to 0 on the left, right and top borders (and near 0 at the bottom), and
   RGB is set to 0 wherever the 8-bit alpha is 0, which keeps the PNGs small.

``cloth.png`` is an opaque light checkerboard with darker grid lines, used to show the cloth's
deformation when texturing is switched off.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import imageio.v3 as iio
import numpy as np

WIDTH, HEIGHT = 256, 512
CLOTH_SIZE = 256
N_FLAMES = 8

# One tongue: (x0, half_width, height, lean, sway, sway_freq, sway_phase, base); x in [-1, 1]
# across, y in [0, 1] up; the tongue rises from y = base to y = base + height.
# Each flame: its tongues, domain-warp strength, lick (erosion) strength.
FLAMES = [
    # 0: classic teardrop
    ([(0.0, 0.50, 0.80, 0.00, 0.03, 0.8, 0.0, 0.04)], 0.10, 0.45),
    # 1: tall and thin
    ([(0.0, 0.26, 0.94, 0.00, 0.04, 1.2, 0.3, 0.04)], 0.07, 0.35),
    # 2: wide and low, bushy
    ([(0.0, 0.92, 0.55, 0.00, 0.00, 0.0, 0.0, 0.04), (-0.40, 0.42, 0.60, -0.10, 0.03, 1.0, 0.1, 0.04),
      (0.40, 0.42, 0.58, 0.10, 0.03, 1.0, 0.6, 0.04)], 0.12, 0.55),
    # 3: forked into two tongues
    ([(-0.04, 0.40, 0.86, -0.46, 0.03, 1.0, 0.0, 0.04), (0.04, 0.40, 0.78, 0.44, 0.03, 1.0, 0.5, 0.04)],
     0.08, 0.35),
    # 4: leaning to the right, as if in wind
    ([(-0.28, 0.44, 0.88, 0.80, 0.02, 0.7, 0.2, 0.04)], 0.08, 0.40),
    # 5: flickering licks: a rounded body throwing several thin, wavering licks
    ([(0.0, 0.58, 0.60, 0.00, 0.02, 1.0, 0.0, 0.04), (-0.28, 0.20, 0.70, -0.15, 0.05, 1.6, 0.1, 0.12),
      (0.04, 0.22, 0.84, 0.05, 0.06, 1.8, 0.7, 0.12), (0.30, 0.19, 0.62, 0.18, 0.05, 1.5, 0.4, 0.12)],
     0.14, 0.60),
    # 6: crown of three tongues
    ([(0.0, 0.62, 0.40, 0.00, 0.00, 0.0, 0.0, 0.04), (-0.34, 0.24, 0.68, -0.25, 0.03, 1.0, 0.2, 0.06),
      (0.0, 0.26, 0.90, 0.00, 0.03, 1.0, 0.6, 0.04), (0.34, 0.24, 0.66, 0.25, 0.03, 1.0, 0.9, 0.06)],
     0.08, 0.35),
    # 7: S-curved, leaning left with a strong sway
    ([(0.15, 0.38, 0.92, -0.45, 0.20, 1.0, 0.0, 0.04)], 0.09, 0.40),
]

# Colour ramp: heat -> RGB in [0, 1].
RAMP_HEAT = np.array([0.0, 0.2, 0.45, 0.7, 1.0])
RAMP_RGB = np.array([
    [0.45, 0.02, 0.00],   # dark red
    [0.85, 0.12, 0.02],   # red
    [1.00, 0.45, 0.05],   # orange
    [1.00, 0.80, 0.25],   # yellow
    [1.00, 0.97, 0.82],   # yellow-white
])


def smoothstep(edge0: float, edge1: float, x: np.ndarray) -> np.ndarray:
    """Hermite step from 0 at ``edge0`` to 1 at ``edge1`` (either order)."""
    t = np.clip((x - edge0) / (edge1 - edge0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def value_noise(rng: np.random.Generator, u: np.ndarray, v: np.ndarray, cells_u: int,
                cells_v: int) -> np.ndarray:
    """Smoothly interpolated lattice noise in [0, 1] at ``(u, v)`` in [0, 1]^2."""
    lattice = rng.random((cells_v + 1, cells_u + 1))
    fu, fv = np.clip(u, 0.0, 1.0) * cells_u, np.clip(v, 0.0, 1.0) * cells_v
    iu = np.minimum(fu.astype(int), cells_u - 1)
    iv = np.minimum(fv.astype(int), cells_v - 1)
    tu, tv = smoothstep(0.0, 1.0, fu - iu), smoothstep(0.0, 1.0, fv - iv)
    top = lattice[iv, iu] * (1 - tu) + lattice[iv, iu + 1] * tu
    bottom = lattice[iv + 1, iu] * (1 - tu) + lattice[iv + 1, iu + 1] * tu
    return top * (1 - tv) + bottom * tv


def fbm(rng: np.random.Generator, u: np.ndarray, v: np.ndarray, cells_u: int, cells_v: int,
        octaves: int = 4) -> np.ndarray:
    """Fractal sum of value noise, roughly in [-1, 1]."""
    total, amplitude, norm = np.zeros_like(u), 1.0, 0.0
    for octave in range(octaves):
        scale = 2 ** octave
        total += amplitude * (2.0 * value_noise(rng, u, v, cells_u * scale, cells_v * scale) - 1.0)
        norm += amplitude
        amplitude *= 0.5
    return total / norm


def tongue_heat(x: np.ndarray, y: np.ndarray, tongue: tuple) -> np.ndarray:
    """Heat of one tongue at ``(x, y)`` (x in [-1, 1] across, y in [0, 1] from the base up)."""
    x0, half_width, height, lean, sway, freq, phase, base = tongue
    s = (y - base) / height
    sc = np.clip(s, 0.0, 1.0)
    centre = x0 + lean * sc ** 1.5 + sway * np.sin(2 * np.pi * (freq * sc + phase))
    width = half_width * np.sqrt(smoothstep(-0.06, 0.22, s)) * (1.0 - sc) ** 0.9 + 1e-6
    across = np.clip(1.0 - ((x - centre) / width) ** 2, 0.0, 1.0)
    profile = smoothstep(-0.06, 0.12, s) * (1.0 - sc) ** 0.7
    return across * profile


def make_flame(index: int) -> np.ndarray:
    """Flame texture ``index`` (0..7) as a (512, 256, 4) uint8 RGBA array, row 0 the tip."""
    tongues, warp, licks = FLAMES[index]
    rng = np.random.default_rng(1000 + index)
    u = (np.arange(WIDTH) + 0.5) / WIDTH
    v = 1.0 - (np.arange(HEIGHT) + 0.5) / HEIGHT        # v = 0 at the base (bottom row)
    u, v = np.meshgrid(u, v)
    x = 2.0 * u - 1.0

    # Domain warp, stronger higher up.
    wobble = 0.3 + v
    xw = x + warp * wobble * fbm(rng, u, v, 3, 4)
    yw = v + 0.4 * warp * wobble * fbm(rng, u, v, 3, 4)
    heat = np.max([tongue_heat(xw, yw, t) for t in tongues], axis=0)

    # Roughen the body; erode the upper part into licks with vertically stretched noise.
    heat = heat * (1.0 + 0.25 * fbm(rng, u, v, 8, 8))
    heat -= licks * v ** 1.5 * (0.5 + 0.5 * fbm(rng, u, v, 10, 3))
    heat = np.clip(heat, 0.0, None)
    heat /= heat.max()

    # Fade to nothing at the left, right and top borders and just above the bottom one.
    window = (smoothstep(1.0, 0.9, np.abs(x)) * smoothstep(1.0, 0.94, v) * smoothstep(0.0, 0.03, v))
    heat *= window

    rgb = np.stack([np.interp(heat, RAMP_HEAT, RAMP_RGB[:, c]) for c in range(3)], axis=-1)
    alpha = smoothstep(0.0, 0.45, heat)
    rgba = np.rint(np.concatenate([rgb, alpha[..., None]], axis=-1) * 255.0).astype(np.uint8)
    rgba[rgba[..., 3] == 0, :3] = 0
    return rgba


def make_cloth(cells: int = 8, line_px: int = 2) -> np.ndarray:
    """Opaque light checkerboard with grid lines, (256, 256, 4) uint8."""
    idx = np.arange(CLOTH_SIZE)
    cell = CLOTH_SIZE // cells
    checker = ((idx[:, None] // cell) + (idx[None, :] // cell)) % 2
    grey = np.where(checker == 0, 235, 200)
    line = ((idx % cell) < line_px)
    grey = np.where(line[:, None] | line[None, :], 90, grey)
    rgba = np.empty((CLOTH_SIZE, CLOTH_SIZE, 4), np.uint8)
    rgba[..., 0] = grey
    rgba[..., 1] = grey
    rgba[..., 2] = np.minimum(grey + 10, 255)   # a faint cool tint
    rgba[..., 3] = 255
    return rgba


def generate_all() -> dict[str, np.ndarray]:
    """All textures, keyed by file name."""
    images = {f"flame_{i}.png": make_flame(i) for i in range(N_FLAMES)}
    images["cloth.png"] = make_cloth()
    return images


def main(argv: list[str] | None = None) -> int:
    """Write the textures beside this script, or with ``--check`` compare against them."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true",
                        help="regenerate in memory and fail if a committed PNG differs")
    args = parser.parse_args(argv)
    folder = Path(__file__).resolve().parent
    failed = []
    for name, image in generate_all().items():
        path = folder / name
        if args.check:
            if not path.is_file():
                failed.append(f"{name}: missing")
            elif not np.array_equal(iio.imread(path), image):
                failed.append(f"{name}: pixels differ from the generator's output")
        else:
            iio.imwrite(path, image, extension=".png", optimize=True)
            print(f"wrote {path.name} ({path.stat().st_size // 1024} KB)")
    for message in failed:
        print(message, file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
