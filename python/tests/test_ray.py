"""The Ray executor on a local Ray instance: the same table as the command line."""

import os

import pytest

import pursuit

if os.environ.get("PURSUIT_REQUIRE_RAY") != "1":
    pytest.importorskip("ray")


def test_sweep_on_ray_equals_the_cli(cli, root, tmp_path):
    import ray

    spec = root / "python" / "tests" / "data" / "small_sweep.toml"
    cli("sweep", spec, "--out", tmp_path, "--quiet")
    ref = (tmp_path / "results.csv").read_text()
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        got = pursuit.sweep(spec, executor="ray")
    finally:
        ray.shutdown()
    assert got.csv == ref
