"""Run the paper's adaptive case from Python and plot |e|(t), φ(t) and λ(t) with matplotlib.

    pip install ./python matplotlib
    python python/examples/plot_run.py          # writes paper_run.png
"""

import pathlib

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import pursuit  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[2]

res = pursuit.run(ROOT / "examples/scenarios/paper.toml")
tr = res.trace
fig, ax = plt.subplots(3, 1, sharex=True, figsize=(7, 7))
ax[0].semilogy(tr["t"], tr["e_norm"])
ax[0].set_ylabel("|e| [m]")
ax[1].plot(tr["t"], tr["phi_deg"])
ax[1].set_ylabel("φ [deg]")
ax[2].plot(tr["t"], tr["lambda"])
ax[2].set_ylabel("λ [1/s]")
ax[2].set_xlabel("t [s]")
fig.suptitle(f"paper, adaptive λ: settles in {res.summary['settle_time_s']} s")
fig.tight_layout()
fig.savefig("paper_run.png", dpi=120)
print("wrote paper_run.png")
