"""Force-sensor calibration by least squares, as in Appendix B of S.C. Ho (1995).

The two-axis sensor (B.1): ``F = K V + v`` with F = [F_x, F_y] in gram-weight (gw), V =
[V_x, V_y] the A/D converter's codes, K (2×2, gw/code) and the offsets v (gw). The z-axis
sensor (B.5): ``F_z = K_z V_z + v_z``.

Two ways to fit the two-axis model are offered:

- ``method="thesis"`` (default) — the thesis's procedure. Invert B.1 to ``V = A F − v'``
  (B.2, ``A = K⁻¹``, ``v' = K⁻¹ v``); with F_y = 0 it becomes ``V = [a11, a21]ᵀ F_x − v'``
  (B.3), so each channel's readings under the pure-F_x loadings are fitted by a straight
  line in F_x (slope a11, a21), likewise under the pure-F_y loadings (a12, a22). Both
  loadings measure the same zero-force reading −v', so v' is the mean of their two
  intercepts per channel. Then ``K = A⁻¹`` and ``v = K v'``. This reproduces B.4's matrix
  to the printed precision in k11 and k12 and within 0.001 and 0.002 in k21 and k22; v_x to
  the printed precision; v_y comes out 0.51 against the printed 0.67 (see :data:`NOTES`).
- ``method="direct"`` — the 2-D least squares of B.1 itself: ``F_x`` and ``F_y`` each
  regressed on ``(V_x, V_y, 1)`` over every row. It minimises the force residuals, so its
  RMS residual is the smallest, but it lands further from B.4 (k21 −0.078, k22 1.742): it
  errs in V (the forces were set, the readings are the noisy side), which the thesis's
  regression of V on F does not.

The z-axis sensor likewise: ``"thesis"`` regresses V_z on F_z (``V_z = a F_z + c``) and
inverts (``K_z = 1/a``, ``v_z = −c/a``); ``"direct"`` regresses F_z on V_z. The thesis's
regression gives a = 0.90428, c = −3.01425: eq. B.6's printed numbers, 0.904 and −3.014 —
but B.6 prints them as ``F_z = 0.904 V_z − 3.014``, the two sides swapped: Table B.2's own
rows (1000 gw → codes 903 and 895) contradict that form (it gives 810 gw), and agree with
``V_z = 0.904 F_z − 3.014``, i.e. ``F_z = 1.106 V_z + 3.333``. The rig file's
``[io.force]`` takes F = K V + v, so :func:`rig_toml` writes K_z = 1.106, v_z = 3.333.

Every fit reports the forward residuals ``F − (K V + v)`` in gw. Input is CSV with a header
naming units (``fx_gw, fy_gw, vx_code, vy_code`` and ``fz_gw, vz_code``; an optional
``test`` column; ``#`` lines are comments); the thesis's Tables B.1 and B.2 ship in
``knee_ctl/data/calibration/``. A bad file raises :class:`CalibrationError` naming the file,
line and column.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from knee_ctl.config import input_bounds as lim

#: Eq. B.4 as printed: F = K V + v (gw, codes).
THESIS_B4 = {"k_xy_gw_per_code": [[1.781, -0.046], [-0.089, 1.750]], "offset_xy_gw": [-0.56, 0.67]}
#: Eq. B.6's two numbers as printed (slope, intercept); see the module docstring for which
#: way round they go.
THESIS_B6 = {"slope": 0.904, "intercept": -3.014}

XY_COLUMNS = ("fx_gw", "fy_gw", "vx_code", "vy_code")
Z_COLUMNS = ("fz_gw", "vz_code")
METHODS = ("thesis", "direct")

NOTES = [
    "B.4's k11 and k12 are reproduced to the printed precision (1.7808, -0.0457), k21 and k22 within "
    "0.001 and 0.002 (-0.0881 against -0.089, 1.7521 against 1.750), v_x too (-0.556) and v_y not "
    "(0.508 against 0.67, 0.16 gw off). All four differences are well inside the data's own "
    "uncertainty (bootstrap over the rows of Table B.1, 2000 resamples: standard error 0.002-0.005 "
    "in K, 0.6 gw in v_x and 0.75 gw in v_y; fitting single tests moves v_y between -1.3 and +2.4 "
    "gw). Every row is as the text prints it; the one reading a misread digit could explain, Test 1 "
    "V_y = 16 at 415 gw (neighbours 9 and 10), would if read as 10 give k21 = -0.0886 and "
    "v = [-0.562, 0.731] (k21 and v_x as printed, v_y 0.06 above); suggestive, not applied. Not tuned.",
    "B.6 prints its coefficients as F_z = 0.904 V_z - 3.014; Table B.2 gives exactly 0.904 and "
    "-3.014 (0.90428, -3.01425) as the slope and intercept of V_z on F_z instead, so the printed "
    "form has its two sides swapped (as B.2 inverts B.1 for the two-axis sensor): read as printed "
    "it turns the table's 1000 gw (codes 903, 895) into 810 gw. The forward model is "
    "F_z = 1.106 V_z + 3.333.",
]


class CalibrationError(ValueError):
    """A calibration table is unusable; the message names the file, line and column."""


@dataclass
class Table:
    """Readings of one sensor: one array per column (forces in gw, readings in codes)."""

    source: str
    columns: dict[str, np.ndarray]
    lines: np.ndarray  # the file's line number of each row

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def __len__(self) -> int:
        return len(self.lines)


def shipped_table(name: str) -> str:
    """The text of a shipped table: ``"xy"`` (Table B.1) or ``"z"`` (Table B.2)."""
    fname = {"xy": "thesis_table_b1_xy.csv", "z": "thesis_table_b2_z.csv"}[name]
    return resources.files("knee_ctl").joinpath(f"data/calibration/{fname}").read_text()


def parse_table(text: str, source: str, required: tuple[str, ...]) -> Table:
    """Parses CSV text with a header; every required column must be present and numeric."""
    numbered = [(i + 1, line) for i, line in enumerate(text.splitlines()) if line.strip() and not line.lstrip().startswith("#")]
    if not numbered:
        raise CalibrationError(f"{source}: no header line; the first line must name the columns {', '.join(required)}")
    if len(numbered) - 1 > lim.CALIBRATION_MAX_ROWS:
        raise CalibrationError(f"{source}: {len(numbered) - 1} rows, more than the {lim.CALIBRATION_MAX_ROWS} a calibration table may hold")
    reader = csv.reader(io.StringIO("\n".join(line for _, line in numbered)))
    try:
        rows = list(reader)
    except csv.Error as e:
        raise CalibrationError(f"{source}: not a CSV table ({lim.one_line(str(e))})") from None
    if len(rows[0]) > lim.CALIBRATION_MAX_COLUMNS:
        raise CalibrationError(f"{source}: {len(rows[0])} columns, more than the {lim.CALIBRATION_MAX_COLUMNS} a calibration table may have")
    header = [h.strip() for h in rows[0]]
    missing = [c for c in required if c not in header]
    if missing:
        raise CalibrationError(
            f"{source}: missing column(s) {', '.join(missing)}; the header must name {', '.join(required)} (forces in gram-weight, ADC codes), found {', '.join(header) or 'nothing'}"
        )
    index = {c: header.index(c) for c in required}
    values: dict[str, list[float]] = {c: [] for c in required}
    lines = []
    # Fewer rows than lines only if a quoted field spans lines; the row-length check below reports those.
    for (lineno, _), row in zip(numbered[1:], rows[1:], strict=False):
        if len(row) != len(header):
            raise CalibrationError(f"{source} line {lineno}: {len(row)} values for {len(header)} columns ({', '.join(header)})")
        for c in required:
            cell = row[index[c]].strip()
            try:
                v = float(cell)
            except ValueError:
                raise CalibrationError(f"{source} line {lineno}, column {c}: {cell!r} is not a number") from None
            if not math.isfinite(v):
                raise CalibrationError(f"{source} line {lineno}, column {c}: {cell!r} must be finite")
            values[c].append(v)
        lines.append(lineno)
    return Table(source, {c: np.array(v, dtype=float) for c, v in values.items()}, np.array(lines, dtype=int))


def read_table(path: str | Path | None, kind: str) -> Table:
    """Reads an ``"xy"`` or ``"z"`` table from ``path``, or the shipped thesis table if None."""
    required = XY_COLUMNS if kind == "xy" else Z_COLUMNS
    if path is None:
        name = "Table B.1" if kind == "xy" else "Table B.2"
        return parse_table(shipped_table(kind), f"thesis {name}", required)
    p = Path(path)
    try:
        text = lim.read_text(p, lim.CALIBRATION_MAX_BYTES, "calibration table")
    except lim.InputError as e:
        raise CalibrationError(str(e)) from None
    return parse_table(text, str(p), required)


def _line(x: np.ndarray, y: np.ndarray, what: str, source: str) -> tuple[float, float]:
    """Least-squares y = s x + c; refuses a fit the data cannot determine."""
    if np.ptp(x) == 0:
        raise CalibrationError(f"{source}: singular fit: every row of {what} has the same force ({x[0]:g} gw), so no slope can be found; load the sensor at two or more different forces")
    s, c = np.polyfit(x, y, 1)
    return float(s), float(c)


@dataclass
class Fit:
    """One sensor's model F = K V + v (gw, codes) and how well it fits its table."""

    sensor: str  # "xy" or "z"
    method: str
    source: str
    k: np.ndarray  # (2, 2) or scalar array, gw/code
    offset: np.ndarray  # (2,) or scalar array, gw
    residuals_gw: np.ndarray  # F − (K V + v), one row per reading
    rows: int
    #: The thesis's inverse form (B.2 / the printed B.6): V = A F − v' for "thesis".
    inverse: dict[str, Any] = field(default_factory=dict)

    @property
    def rms_gw(self) -> np.ndarray:
        return np.sqrt(np.mean(self.residuals_gw**2, axis=0))

    @property
    def max_abs_gw(self) -> np.ndarray:
        return np.max(np.abs(self.residuals_gw), axis=0)

    def to_dict(self) -> dict[str, Any]:
        return {
            "method": self.method,
            "source": self.source,
            "rows": self.rows,
            ("k_xy_gw_per_code" if self.sensor == "xy" else "k_z_gw_per_code"): self.k.tolist(),
            ("offset_xy_gw" if self.sensor == "xy" else "offset_z_gw"): self.offset.tolist(),
            "inverse": {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in self.inverse.items()},
            "residual_rms_gw": self.rms_gw.tolist(),
            "residual_max_abs_gw": self.max_abs_gw.tolist(),
            "residuals_gw": self.residuals_gw.tolist(),
        }


def fit_xy(table: Table, method: str = "thesis") -> Fit:
    """Fits B.1 to a two-axis table (columns fx_gw, fy_gw, vx_code, vy_code)."""
    if method not in METHODS:
        raise CalibrationError(f"method {method!r}: must be one of {', '.join(METHODS)}")
    F = np.column_stack((table["fx_gw"], table["fy_gw"]))
    V = np.column_stack((table["vx_code"], table["vy_code"]))
    src = table.source
    inverse: dict[str, Any] = {}
    if method == "thesis":
        mixed = np.nonzero((F[:, 0] != 0) & (F[:, 1] != 0))[0]
        if len(mixed):
            raise CalibrationError(
                f"{src} line {table.lines[mixed[0]]}: fx_gw and fy_gw are both non-zero; the thesis's method (B.3) needs "
                "pure-Fx rows (fy_gw = 0) and pure-Fy rows (fx_gw = 0): use method 'direct' for combined loadings"
            )
        fx_rows, fy_rows = F[:, 1] == 0, F[:, 0] == 0
        for name, sel in (("pure-Fx (fy_gw = 0)", fx_rows), ("pure-Fy (fx_gw = 0)", fy_rows)):
            if sel.sum() < 3:
                raise CalibrationError(f"{src}: too few rows: the thesis's method needs at least 3 {name} rows, found {int(sel.sum())}")
        a11, cx1 = _line(F[fx_rows, 0], V[fx_rows, 0], "the pure-Fx rows", src)
        a21, cy1 = _line(F[fx_rows, 0], V[fx_rows, 1], "the pure-Fx rows", src)
        a12, cx2 = _line(F[fy_rows, 1], V[fy_rows, 0], "the pure-Fy rows", src)
        a22, cy2 = _line(F[fy_rows, 1], V[fy_rows, 1], "the pure-Fy rows", src)
        A = np.array([[a11, a12], [a21, a22]])
        if abs(np.linalg.det(A)) <= 1e-12 * np.max(np.abs(A)) ** 2:
            raise CalibrationError(f"{src}: singular fit: the matrix A of B.2 ({A.tolist()}) cannot be inverted; the two bridges respond alike to Fx and Fy")
        intercept = np.array([(cx1 + cx2) / 2, (cy1 + cy2) / 2])  # the zero-force reading, −v'
        K = np.linalg.inv(A)
        v = -K @ intercept
        inverse = {
            "a_code_per_gw": A,
            "v_prime_code": -intercept,
            "intercepts_code": {"fx_loading": [cx1, cy1], "fy_loading": [cx2, cy2]},
        }
    else:
        if len(F) < 4:
            raise CalibrationError(f"{src}: too few rows: the 2-D least squares needs at least 4 rows, found {len(F)}")
        X = np.column_stack((V, np.ones(len(V))))
        if np.linalg.matrix_rank(X) < 3:
            raise CalibrationError(f"{src}: singular fit: the readings (vx_code, vy_code, 1) are linearly dependent (one loading direction only, or constant codes); load both axes")
        sol = np.linalg.lstsq(X, F, rcond=None)[0]
        K, v = sol[:2].T, sol[2]
    residuals = F - (V @ K.T + v)
    return Fit("xy", method, src, K, v, residuals, len(F), inverse)


def fit_z(table: Table, method: str = "thesis") -> Fit:
    """Fits B.5 to a z-axis table (columns fz_gw, vz_code)."""
    if method not in METHODS:
        raise CalibrationError(f"method {method!r}: must be one of {', '.join(METHODS)}")
    f, vz = table["fz_gw"], table["vz_code"]
    src = table.source
    if len(f) < 3:
        raise CalibrationError(f"{src}: too few rows: the z-axis fit needs at least 3 rows, found {len(f)}")
    inverse: dict[str, Any] = {}
    if method == "thesis":
        a, c = _line(f, vz, "the table", src)
        if abs(a) < 1e-12:
            raise CalibrationError(f"{src}: singular fit: vz_code does not change with fz_gw (slope {a:g}); the sensor does not respond")
        k, off = 1.0 / a, -c / a
        inverse = {"slope_code_per_gw": a, "intercept_code": c}
    else:
        if np.ptp(vz) == 0:
            raise CalibrationError(f"{src}: singular fit: every row has the same vz_code ({vz[0]:g}); the sensor does not respond")
        k, off = (float(x) for x in np.polyfit(vz, f, 1))
    residuals = f - (k * vz + off)
    return Fit("z", method, src, np.array(k), np.array(off), residuals, len(f), inverse)


@dataclass
class Calibration:
    xy: Fit
    z: Fit

    def comparison(self) -> dict[str, Any]:
        """Our coefficients beside the printed B.4 and B.6, with the differences."""
        k, v = self.xy.k, self.xy.offset
        kb, vb = np.array(THESIS_B4["k_xy_gw_per_code"]), np.array(THESIS_B4["offset_xy_gw"])
        out: dict[str, Any] = {
            "B.4": {
                "printed": THESIS_B4,
                "fitted": {"k_xy_gw_per_code": np.round(k, 4).tolist(), "offset_xy_gw": np.round(v, 3).tolist()},
                "difference": {"k_xy_gw_per_code": np.round(k - kb, 4).tolist(), "offset_xy_gw": np.round(v - vb, 3).tolist()},
            }
        }
        if self.z.inverse:
            a, c = self.z.inverse["slope_code_per_gw"], self.z.inverse["intercept_code"]
            out["B.6"] = {
                "printed": THESIS_B6,
                "fitted_as_printed_numbers": {"slope": round(a, 5), "intercept": round(c, 5)},
                "difference": {"slope": round(a - THESIS_B6["slope"], 5), "intercept": round(c - THESIS_B6["intercept"], 5)},
                "reading": "B.6's numbers are the slope and intercept of V_z = a F_z + c (codes on gw); the forward model F_z = K_z V_z + v_z has K_z = 1/a, v_z = -c/a",
            }
        else:
            out["B.6"] = {"printed": THESIS_B6, "note": "the direct method regresses F_z on V_z; use method 'thesis' to compare with B.6's numbers"}
        out["notes"] = NOTES
        return out

    def to_dict(self) -> dict[str, Any]:
        return {"xy": self.xy.to_dict(), "z": self.z.to_dict(), "thesis": self.comparison(), "io_force_toml": rig_toml(self)}


def calibrate(x_table: str | Path | None = None, z_table: str | Path | None = None, method: str = "thesis") -> Calibration:
    """Fits both sensors (the shipped thesis tables by default)."""
    return Calibration(fit_xy(read_table(x_table, "xy"), method), fit_z(read_table(z_table, "z"), method))


def _num(x: float | np.ndarray) -> str:
    return f"{float(x):.6g}"


def rig_toml(cal: Calibration) -> str:
    """A rig file's ``[io.force]`` table with the fitted F = K V + v (keep your rig's
    ``z_coupling``, which this calibration does not measure)."""
    k, v = cal.xy.k, cal.xy.offset
    return (
        f"[io.force]                              # knee-ctl calibrate, method {cal.xy.method}: F = K V + v (gw, ADC codes)\n"
        f"# x-y from {cal.xy.source} ({cal.xy.rows} rows, RMS residual {_num(cal.xy.rms_gw[0])}, {_num(cal.xy.rms_gw[1])} gw);"
        f" z from {cal.z.source} ({cal.z.rows} rows, RMS residual {_num(cal.z.rms_gw)} gw)\n"
        f"k_xy_gw_per_code = [[{_num(k[0, 0])}, {_num(k[0, 1])}], [{_num(k[1, 0])}, {_num(k[1, 1])}]]\n"
        f"offset_xy_gw = [{_num(v[0])}, {_num(v[1])}]\n"
        f"k_z_gw_per_code = {_num(cal.z.k)}\n"
        f"offset_z_gw = {_num(cal.z.offset)}\n"
        "# z_coupling: keep your rig's value (not measured by this calibration)\n"
    )
