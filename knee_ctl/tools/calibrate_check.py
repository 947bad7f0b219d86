"""The reproduction's Appendix B checks: the force-sensor calibration (``knee-ctl calibrate``, :mod:`knee_ctl.tools.calibrate`)
against the printed eqs. B.4 and B.6, from Tables B.1 and B.2 as shipped.

B.4's six coefficients are *matches* with a tolerance per coefficient fixed from the data before
the comparison: twice the coefficient's bootstrap standard error over Table B.1's rows (the
thesis's procedure refitted on 1000 resamples, a fixed generator), or half the printed last
digit where that is larger. B.6's two numbers are matched to their printed digits (the table
gives them exactly; the printed form's sides are swapped, :data:`knee_ctl.tools.calibrate.NOTES`).
The fit's residuals are reported beside the rig's assumed force-sensor noise. They live here,
beside the tool they check (knee_ctl/thesis is below knee_ctl/tools); ``knee-ctl reproduce``
adds them to the report as its Appendix B.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from knee_ctl.thesis.verdict import judge
from knee_ctl.tools import calibrate as cal

#: Bootstrap resamples of Table B.1's rows, and the generator's seed (fixed: the same tolerance every run).
RESAMPLES = 1000
BOOTSTRAP_SEED = 20261222


def _bootstrap_se(table: cal.Table) -> tuple[np.ndarray, np.ndarray]:
    """The standard errors of K (2×2) and v (2) of the thesis's procedure over resampled rows
    (each resample keeps Table B.1's split into pure-F_x and pure-F_y rows)."""
    cols = table.columns
    fx_rows, fy_rows = np.flatnonzero(cols["fy_gw"] == 0), np.flatnonzero(cols["fx_gw"] == 0)
    rng = np.random.default_rng(BOOTSTRAP_SEED)
    ks, vs = [], []
    for _ in range(RESAMPLES):
        pick = np.concatenate((rng.choice(fx_rows, len(fx_rows)), rng.choice(fy_rows, len(fy_rows))))
        t = cal.Table(table.source, {c: v[pick] for c, v in cols.items()}, table.lines[pick])
        try:
            f = cal.fit_xy(t)
        except cal.CalibrationError:
            continue  # a resample with too few distinct loadings
        ks.append(f.k)
        vs.append(f.offset)
    return np.std(ks, axis=0, ddof=1), np.std(vs, axis=0, ddof=1)


def _rig_noise_gw() -> float:
    import tomllib

    from knee_ctl import _native

    return float(tomllib.loads(_native.default_rig_toml())["sensor"]["force_noise_gw"])


def b4(plot: Any = None) -> dict:
    table = cal.read_table(None, "xy")
    fit = cal.fit_xy(table)
    se_k, se_v = _bootstrap_se(table)
    printed_k, printed_v = np.array(cal.THESIS_B4["k_xy_gw_per_code"]), np.array(cal.THESIS_B4["offset_xy_gw"])
    tol_k, tol_v = np.maximum(2 * se_k, 5e-4), np.maximum(2 * se_v, 5e-3)
    names = ["k11", "k12", "k21", "k22", "v_x", "v_y"]
    ours = [*fit.k.ravel(), *fit.offset]
    thesis = [*printed_k.ravel(), *printed_v]
    tols = [*tol_k.ravel(), *tol_v]
    within = [abs(a - b) <= t for a, b, t in zip(ours, thesis, tols, strict=True)]
    rms = np.sqrt(np.mean(fit.residuals_gw**2, axis=0))
    per = "; ".join(f"{n} {a:.4f} vs {b:g} (±{t:.4f}{'' if w else ', OUT'})" for n, a, b, t, w in zip(names, ours, thesis, tols, within, strict=True))
    e = {
        "id": "appB.4",
        "what": "the two-axis force sensor's calibration (B.1–B.4) from Table B.1 by the thesis's procedure (knee-ctl calibrate)",
        "thesis": "K = [[1.781, -0.046], [-0.089, 1.750]] gw/code, v = [-0.56, 0.67] gw",
        "ours": per,
        "unit": "gw/code, gw",
        "rel_error": None,
        "pass": all(within),
        "thesis_text": "Appendix B, eq. B.4",
        "criterion": f"each coefficient within its tolerance; the fit's residual RMS {rms[0]:.2f} / {rms[1]:.2f} gw (F_x / F_y) beside the rig's assumed sensor noise σ = {_rig_noise_gw():g} gw",
        "figure": None,
        "residual_rms_gw": [round(float(x), 3) for x in rms],
        "bootstrap_se": {"k": np.round(se_k, 5).tolist(), "v": np.round(se_v, 4).tolist()},
    }
    return judge(
        e,
        "matches",
        "per coefficient: 2 × its bootstrap standard error over Table B.1's rows, at least half the printed last digit",
        f"the data alone: the thesis's procedure refitted on {RESAMPLES} resamples of Table B.1's rows (seed {BOOTSTRAP_SEED}), before the comparison",
    )


def b6(plot: Any = None) -> dict:
    table = cal.read_table(None, "z")
    fit = cal.fit_z(table)
    a, c = float(fit.inverse["slope_code_per_gw"]), float(fit.inverse["intercept_code"])
    ok = abs(a - cal.THESIS_B6["slope"]) <= 5e-4 and abs(c - cal.THESIS_B6["intercept"]) <= 5e-4
    rms = float(np.sqrt(np.mean(fit.residuals_gw**2)))
    e = {
        "id": "appB.6",
        "what": "the z-axis force sensor's calibration (B.5–B.6) from Table B.2 by the thesis's procedure (V_z regressed on F_z)",
        "thesis": "0.904, -3.014",
        "ours": f"slope {a:.5f} code/gw, intercept {c:.5f} code (forward, as the rig takes it: F_z = {float(fit.k):.4f} V_z + {float(fit.offset):.3f} gw); residual RMS {rms:.2f} gw",
        "unit": "code/gw, code",
        "rel_error": None,
        "pass": ok,
        "thesis_text": "Appendix B, eq. B.6 (printed F_z = 0.904 V_z − 3.014: its sides swapped, Table B.2's own rows say)",
        "criterion": "slope and intercept to the printed digits (± 0.0005)",
        "figure": None,
        "residual_rms_gw": round(rms, 3),
    }
    return judge(e, "matches", "± 0.0005 (half the printed last digit)", "the print's precision")


def checks() -> list[tuple[str, Callable[..., dict]]]:
    return [("appB.4", b4), ("appB.6", b6)]
