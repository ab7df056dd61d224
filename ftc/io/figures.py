"""The paper's figures 3 to 8 from a validation run, as PNG (matplotlib, headless Agg).

Figures are drawn from the trajectory tables of the paper suite (``validation/paper``);
a figure whose runs are not in the suite is skipped. Each PNG is written atomically.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from ftc.files.atomic import atomic_write, check_png

NO_FAULT, NO_FTC, FTC = "a_no_fault", "b_fault_no_ftc", "c_fault_ftc_design"
PRINTED, CORRECTED = "d_fault_ftc_paper_printed", "e_fault_ftc_paper_corrected"
LABELS = {
    NO_FAULT: "without fault",
    NO_FTC: "with fault, without PID-FTTC",
    FTC: "with fault and PID-FTTC (certified design)",
    PRINTED: "printed gains, printed observer",
    CORRECTED: "printed gains, corrected observer",
}


def _save(fig: plt.Figure, path: Path) -> Path:
    try:
        atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=110), check_png)
    finally:
        plt.close(fig)
    return path


def paper_figures(trajs: dict[str, dict[str, np.ndarray]], out: Path) -> list[Path]:
    """Write figures 3-8 for the runs present in ``trajs`` (name -> trajectory columns)."""
    written: list[Path] = []
    if FTC in trajs:
        c = trajs[FTC]
        fig, ax = plt.subplots(figsize=(8, 3.8))
        ax.plot(c["t"], c["f"], "k", lw=1.3, label="f(t)", zorder=5)
        ax.plot(c["t"], c["fhat"], "C0", label=r"$\hat f$ (certified design)")
        for name, style in ((PRINTED, "C3--"), (CORRECTED, "C2:")):
            if name in trajs:
                ax.plot(
                    trajs[name]["t"], trajs[name]["fhat"], style, label=rf"$\hat f$, {LABELS[name]}"
                )
        ax.set(xlabel="t [s]", ylabel="[V]", title="Fig. 3: actuator fault and its estimate")
        ax.legend(fontsize=8)
        written.append(_save(fig, out / "fig3_fault_estimate.png"))

        fig, ax = plt.subplots(figsize=(8, 3.8))
        ax.plot(c["t"], c["u"], "k", label="nominal u(t)")
        ax.plot(c["t"], c["u_f"], "C0", lw=0.8, label=r"PID-FTTC $u_f$ (certified design)")
        if PRINTED in trajs:
            ax.plot(trajs[PRINTED]["t"], trajs[PRINTED]["u_f"], "C3", lw=0.6, alpha=0.7,
                    label=r"$u_f$, " + LABELS[PRINTED])  # fmt: skip
        ax.set(xlabel="t [s]", ylabel="[V]", title="Fig. 4: nominal and PID-FTTC signals")
        ax.legend(fontsize=8)
        written.append(_save(fig, out / "fig4_control.png"))

        for num, (col, label) in enumerate(
            (("theta_m", r"$y_1 = \theta_m$ [rad]"), ("omega_m", r"$y_2 = \omega_m$ [rad/s]"),
             ("theta_l", r"$y_3 = \theta_l$ [rad]")), start=5):  # fmt: skip
            fig, ax = plt.subplots(figsize=(8, 3.8))
            ax.plot(c["t"], c[f"ref_{col}"], "k", lw=2, label="reference model")
            for name, style in ((NO_FAULT, "C2"), (NO_FTC, "C3"), (FTC, "C0")):
                if name in trajs:
                    ax.plot(trajs[name]["t"], trajs[name][col], style, lw=0.8, label=LABELS[name])
            ax.set(xlabel="t [s]", ylabel=label, title=f"Fig. {num}: output {label.split('=')[0]}$")
            ax.legend(fontsize=8)
            written.append(_save(fig, out / f"fig{num}_{col}.png"))

        fig, axs = plt.subplots(4, 1, figsize=(8, 7), sharex=True)
        for ax, col in zip(axs, ("theta_m", "omega_m", "theta_l", "omega_l"), strict=True):
            ax.plot(c["t"], c[col] - c[f"est_{col}"], "C0", lw=0.8)
            ax.set_ylabel(f"{col} error", fontsize=8)
        axs[0].set_title("Fig. 8: errors between faulty states and their estimates")
        axs[-1].set_xlabel("t [s]")
        written.append(_save(fig, out / "fig8_estimation_errors.png"))
    return written
