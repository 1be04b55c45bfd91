"""The Ray executor of :func:`pursuit.sweep`: one task per run."""

from __future__ import annotations

from typing import List


def run_on_ray(scenarios: List[str], base_dir: str) -> List[str]:
    """Run every scenario text as a Ray task; their summaries (JSON texts), in order."""
    import ray

    if not ray.is_initialized():
        ray.init()

    @ray.remote
    def one(text: str, base: str) -> str:
        from pursuit import _native

        return _native.run_summary(text, base)

    return ray.get([one.remote(s, base_dir) for s in scenarios])
