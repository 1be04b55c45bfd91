"""A sweep on a Ray cluster (or a local Ray instance): the same table as `pursuit sweep`.

    pip install ./python ray
    python python/examples/sweep_ray.py            # a local Ray instance on this machine
    RAY_ADDRESS=ray://head:10001 python python/examples/sweep_ray.py   # a cluster
"""

import os
import pathlib

import ray

import pursuit

ROOT = pathlib.Path(__file__).resolve().parents[2]
ray.init(address=os.environ.get("RAY_ADDRESS"))
res = pursuit.sweep(ROOT / "examples/sweeps/paper_lambda_T.toml", executor="ray")
lam, T, settle = (res.columns[k] for k in ("controller.lambda.initial", "drive.T", "settle_time_s"))
for a, b, s in zip(lam, T, settle):
    print(f"lambda_0 = {a:5.1f}, T = {b:.3f} s: settles in {s} s")
