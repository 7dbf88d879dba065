"""The benchmark runner's --quick mode on the CPU: shape and sanity of its output, never its speed."""

from __future__ import annotations

import importlib.util
import json
import math

import pytest


def _numbers(value, where=""):
    """Every number inside a JSON value, with where it was found."""
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return
    if isinstance(value, (int, float)):
        yield where, value
    elif isinstance(value, dict):
        for k, v in value.items():
            yield from _numbers(v, f"{where}.{k}")
    elif isinstance(value, list):
        for i, v in enumerate(value):
            yield from _numbers(v, f"{where}[{i}]")


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    from bench.runner import main

    out = tmp_path_factory.mktemp("bench")
    doc = main(["--quick", "--device", "cpu", "--out", str(out)])
    return out, doc


def test_quick_writes_json_with_every_section(quick_run):
    out, doc = quick_run
    on_disk = json.loads((out / "bench.json").read_text())
    assert on_disk["results"] == json.loads(json.dumps(doc["results"]))
    for key in ("versions", "host", "devices", "workload", "bytes_per_point", "report", "results", "skipped",
                "peers", "renderer", "compile_s", "notes"):
        assert key in on_disk, key
    assert on_disk["versions"]["warp"] and on_disk["versions"]["silkflame_warp"]
    assert on_disk["devices"]["cpu"]["name"]


def test_quick_figures_are_positive_and_finite(quick_run):
    _, doc = quick_run
    sim = {(r["impl"], r["flames"]) for r in doc["results"] if r["mode"] == "sim"}
    assert {("warp", 1), ("warp", 144), ("numpy", 1), ("numpy", 144)} <= sim
    if doc["peers"]["newton"]["available"]:
        assert {("newton", 1), ("newton", 144)} <= sim
        assert all(a["ok"] for a in doc["peers"]["agreement"])
    else:
        assert doc["peers"]["newton"]["reason"]
    assert any(r["mode"] == "sim+usd" for r in doc["results"])
    assert doc["renderer"]["available"] == any(r["mode"] == "sim+render" for r in doc["results"])
    for r in doc["results"]:
        assert r["device_name"]
        assert {"median", "min", "max"} <= set(r["fps"])
        assert r["fps"]["min"] <= r["fps"]["median"] <= r["fps"]["max"]
        assert len(r["rates"]) >= 3
        if r["impl"] == "warp" and r["mode"] == "sim":
            assert 0 < r["roofline"]["fraction"] and "touched_fraction" in r["roofline"]
        for where, x in _numbers(r):
            assert math.isfinite(x) and x > 0, (r["impl"], r["mode"], r["flames"], where, x)
    for where, x in _numbers(doc["devices"]["cpu"]["copy_bandwidth"]):
        assert math.isfinite(x) and x > 0, where


def test_quick_keeps_the_reports_figures(quick_run):
    _, doc = quick_run
    report = doc["report"]
    assert report["flames"] == [1, 4, 9, 16, 25, 36, 49, 64, 81, 100, 121, 144]
    assert len(report["fps"]) == 4 and "render-loop" in report["label"]
    for fps in report["fps"].values():
        assert len(fps) == 12 and all(math.isfinite(x) and x > 0 for x in fps)


def test_quick_writes_the_plot_when_matplotlib_is_installed(quick_run):
    out, doc = quick_run
    if importlib.util.find_spec("matplotlib") is None:
        assert doc["plot"] is None
        pytest.skip("matplotlib not installed (bench extra)")
    png = out / "bench.png"
    assert doc["plot"] == "bench.png" and png.stat().st_size > 1000
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_tiled_block_sizes_study_runs_and_marks_the_default(tmp_path):
    from bench import tiled_blocks

    doc = tiled_blocks.main(["--device", "cpu", "--flames", "4", "1048576", "--block-dims", "32", "64",
                             "--frames-per-call", "1", "3", "--seconds", "0.01", "--runs", "3",
                             "--max-frame-s", "0.001", "--out", str(tmp_path / "out")])
    rows = doc["rows"]
    expected = [(32, 1), (64, 1), (128, 1), (32, 3), (64, 3), (128, 3)]
    assert [(r["block_dim"], r["frames_per_call"]) for r in rows] == expected
    assert [r["block_dim"] for r in rows if r["default"]] == [128, 128]  # a lane per point for few flames
    assert all(r["fps"]["min"] <= r["fps"]["median"] <= r["fps"]["max"] and len(r["rates"]) == 3 for r in rows)
    assert all(("roofline_fraction" in r) == (r["frames_per_call"] == 1) for r in rows)
    # the size guard: a million flames, predicted from 4, is skipped, not run for minutes
    assert [s["flames"] for s in doc["skipped"]] == [1048576] and "too slow" in doc["skipped"][0]["reason"]
    assert {r["flames"] for r in rows} == {4}
    assert json.loads((tmp_path / "out" / "tiled_blocks.json").read_text())["rows"] == json.loads(json.dumps(rows))


def test_export_overlap_times_both_loops_and_writes_json(tmp_path):
    from bench import export_overlap

    doc = export_overlap.main(["--device", "cpu", "--flames", "2", "--frames", "3", "--runs", "2",
                               "--out", str(tmp_path / "out")])
    assert [r["case"] for r in doc["rows"]] == ["simulate", "one after another"] and doc["frames_written"] == 4
    assert all(len(r["rates"]) == 2 and r["fps"]["min"] <= r["fps"]["median"] <= r["fps"]["max"] for r in doc["rows"])
    assert doc["simulate_over_one_after_another"] == doc["rows"][0]["fps"]["median"] / doc["rows"][1]["fps"]["median"]
    assert json.loads((tmp_path / "out" / "export_overlap_cpu.json").read_text())["rows"] == doc["rows"]


def test_cache_runs_both_writers_through_the_command_line_and_compares_their_files(tmp_path):
    from bench import cache

    doc = cache.main(["--flames", "4", "--frames", "3", "--runs", "1", "--jobs", "2", "--out", str(tmp_path / "out"),
                      "--work", str(tmp_path / "work")])
    assert json.loads((tmp_path / "out" / "cache.json").read_text())["rows"] == json.loads(json.dumps(doc["rows"]))
    assert doc["cores"] >= 1 and doc["cpu"] and doc["versions"]["usd"] and doc["jobs"] == 2
    scaling = doc["core_scaling"]["counts"]  # the loop alone, then in half the cores and every core at once
    assert [c["processes"] for c in scaling] == sorted({1, max(1, doc["cores"] // 2), doc["cores"]})
    assert scaling[0]["effective_cores"] == 1.0
    assert all(0 < c["effective_cores"] <= c["processes"] * 1.5 for c in scaling)
    (row,) = doc["rows"]
    assert (row["flames"], row["frames_written"], row["flame_frames"], row["run_chooses_jobs"]) == (4, 4, 16, 1)
    assert row["same_read_back"] is True  # --jobs 2 wrote the file --jobs 1 wrote, as read back
    assert set(row["cases"]) == {"single", "parallel"} and row["parallel_over_single"] > 0
    for case in row["cases"].values():
        assert len(case["seconds"]) == 1 and case["min_s"] <= case["median_s"] <= case["max_s"]
        assert case["peak_rss"] > 0 and case["printed"].startswith("simulated 3 frames") and "wrote " in case["printed"]
    assert row["raw_write"]["bytes"] == row["bytes"] > 0 and row["raw_write"]["MBps"] > 0
    assert (doc["plot"] == "cache.png") == (importlib.util.find_spec("matplotlib") is not None)
    assert list((tmp_path / "work").iterdir()) == []  # every export, and the raw write's file, removed


@pytest.mark.parametrize("module", ["runner", "tiled_blocks", "render_fps", "export_overlap"])
def test_bench_tools_refuse_an_unknown_device_in_one_line(tmp_path, module):
    tool = importlib.import_module(f"bench.{module}")
    with pytest.raises(SystemExit) as exit_info:
        tool.main(["--device" if module != "render_fps" else "--devices", "gpu", "--out", str(tmp_path / "o")])
    message = str(exit_info.value.code)
    assert "\n" not in message and "device 'gpu' is unknown: use cpu, cuda or cuda:N" in message
    assert not (tmp_path / "o").exists()  # refused before anything was written
