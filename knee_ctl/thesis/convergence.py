"""Chapter 4's closed forms as a convergence test: the lockstep's error against each printed
equation (corrected where the print is wrong) must fall toward 0 as Ts2 falls.

The derivations differentiate θ continuously and apply the force continuously; the target
differences θ over one tick, holds the torque for the tick and acts one tick after the
interpreter's instant. Each of those is first order in Ts2, so the error should fall as Ts2¹.
A case is run at every Ts2 of :data:`TS2_S`; the order is the least-squares slope of
log |error| against log Ts2, and the value at Ts2 → 0 is Richardson's extrapolation from the
two shortest periods with that order.

Each equation runs in its own case: 4.18 and 4.33 are derived with K_c = K_d = 0 (the link's
viscous friction set to 0), 4.23 and 4.40 with K_p = 0, 4.26 and 4.43 at critical damping;
4.16 and 4.32 are the general under-damped forms (the rig's B as K_c, K_d 0.5). 4.33, 4.32
and 4.43 give the speed at the interpreter's instants NΔt; the mean speed over an interval is
a formula derived here (``closed_form.steady_mean_velocity``), in a row of its own.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from knee_ctl.thesis import closed_form as th
from knee_ctl.thesis.one_dof import OneDofCase, inertia, run, theta, viscous
from knee_ctl.thesis.verdict import judge

#: The inner periods of the test, s (Δt = 2 ms is a whole number of each).
TS2_S = (200e-6, 100e-6, 50e-6, 25e-6)
#: First order expected (see the module's docstring), ± this.
ORDER_TOLERANCE = 0.3
#: The extrapolated error must be below this (relative): what remains at Ts2 → 0 is the
#: second-order remainder of the extrapolation and the plant's RK4.
LIMIT_TOLERANCE = 1e-3
#: An error below this at every Ts2 is exact: a steady speed with K_p = 0 is a constant θ̇,
#: which the one-tick difference gets right at any Ts2 (eq. 4.40 measures 3–4e-7 at every
#: Ts2, with no trend: the settling's and RK4's remainder).
EXACT = 1e-5
SOURCE = "first order in Ts2 from the sampled law (one-tick difference, torque held a tick, acting a tick after the instant); the extrapolated remainder is second order"


@dataclass(frozen=True)
class Converged:
    ts2_s: tuple[float, ...]
    values: tuple[float, ...]
    thesis: float

    @property
    def errors(self) -> np.ndarray:
        return (np.array(self.values) - self.thesis) / abs(self.thesis)

    @property
    def exact(self) -> bool:
        return bool(np.all(np.abs(self.errors) < EXACT))

    @property
    def order(self) -> float:
        if self.exact:
            return float("nan")
        return float(np.polyfit(np.log(self.ts2_s), np.log(np.abs(self.errors)), 1)[0])

    @property
    def limit(self) -> float:
        """The value at Ts2 → 0 (Richardson, from the two shortest periods)."""
        if self.exact:
            return self.values[-1]
        r = self.ts2_s[-2] / self.ts2_s[-1]
        p = self.order
        return self.values[-1] + (self.values[-1] - self.values[-2]) / (r**p - 1.0)

    @property
    def limit_error(self) -> float:
        return (self.limit - self.thesis) / abs(self.thesis)

    @property
    def monotone(self) -> bool:
        e = np.abs(self.errors)
        return bool(np.all(np.diff(e) < 0.0))

    def ok(self) -> bool:
        if self.exact:
            return True
        return self.monotone and abs(self.order - 1.0) <= ORDER_TOLERANCE and abs(self.limit_error) <= LIMIT_TOLERANCE


def stopping(case: OneDofCase) -> float:
    _, th_ = theta(run(case))
    return float(th_[-1] - th_[0])


def _instants(case: OneDofCase) -> tuple[np.ndarray, np.ndarray]:
    t, th_ = theta(run(case))
    return t, th_


def speed_at_instants(case: OneDofCase, settle_s: float = 0.5) -> float:
    """The steady speed at the interpreter's instants NΔt (when the command of the cycle at
    NΔt lands, one tick later): θ's one-tick difference there, averaged after `settle_s`."""
    t, th_ = _instants(case)
    k = round(case.dt_s / case.ts2_s)
    idx = np.arange(k + 1, len(t), k)
    idx = idx[t[idx] >= settle_s]
    return float(np.mean((th_[idx] - th_[idx - 1]) / case.ts2_s))


def mean_speed(case: OneDofCase, settle_s: float = 0.5) -> float:
    """The slope of θ over whole interpreter periods after `settle_s`."""
    t, th_ = _instants(case)
    k = round(case.dt_s / case.ts2_s)
    i0 = int(np.searchsorted(t, settle_s)) // k * k
    n = (len(t) - 1 - i0) // k * k
    return float((th_[i0 + n] - th_[i0]) / (t[i0 + n] - t[i0]))


def converge(case: OneDofCase, measure, thesis: float, ts2_s: tuple[float, ...] = TS2_S) -> Converged:
    return Converged(tuple(ts2_s), tuple(measure(replace(case, ts2_s=h)) for h in ts2_s), thesis)


def critical_kd(case: OneDofCase) -> OneDofCase:
    return replace(case, kd=th.critical_damping_min_kd(inertia(case), case.kp, viscous(case)))


def cases() -> list[tuple[str, str, OneDofCase, str]]:
    """(id, what, case, quantity) for every equation, each in the case its derivation assumes."""
    release = OneDofCase(kp=540.0, kd=0.0, v0_rad_s=0.5, duration_s=1.0)
    push = OneDofCase(kp=540.0, kd=0.0, load_nm=1.0, duration_s=1.5)
    return [
        ("eq4.18", "distance after release at 0.5 rad/s, K_c = K_d = 0 (K_p 540)", replace(release, viscous_nm_s_per_rad=0.0), "stop"),
        ("eq4.16", "distance after release at 0.5 rad/s, under-damped in general (K_p 540, K_d 0.5, K_c = B)", replace(release, kd=0.5), "stop"),
        ("eq4.23", "distance after release at 0.5 rad/s, K_p = 0 (K_d 5, K_c = B)", replace(release, kp=0.0, kd=5.0), "stop"),
        ("eq4.26", "distance after release at 0.5 rad/s, critical (K_p 60)", critical_kd(replace(release, kp=60.0)), "stop"),
        ("eq4.33", "speed at the instants NΔt under 1 N·m, K_c = K_d = 0 (K_p 540)", replace(push, viscous_nm_s_per_rad=0.0), "instant"),
        ("eq4.32", "speed at the instants NΔt under 1 N·m, under-damped in general (K_p 540, K_d 0.5, K_c = B)", replace(push, kd=0.5), "instant"),
        ("eq4.40", "steady speed under 1 N·m, K_p = 0 (K_d 5, K_c = B)", replace(push, kp=0.0, kd=5.0), "instant"),
        ("eq4.43", "speed at the instants NΔt under 1 N·m, critical (K_p 60)", critical_kd(replace(push, kp=60.0)), "instant"),
        ("derived:mean-speed", "mean speed over an interval under 1 N·m (derived here: (g V_f + h F)/Δt), K_p 540, K_d 0.5, K_c = B", replace(push, kd=0.5), "mean"),
    ]


def thesis_value(case: OneDofCase, quantity: str) -> float:
    m, kc = inertia(case), viscous(case)
    if quantity == "stop":
        return th.stopping_distance(case.v0_rad_s, m, case.kp, case.kd, case.dt_s, kc)
    if quantity == "instant":
        return th.steady_velocity(case.load_nm, m, case.kp, case.kd, case.dt_s, kc)
    return th.steady_mean_velocity(case.load_nm, m, case.kp, case.kd, case.dt_s, kc)


MEASURES = {"stop": stopping, "instant": speed_at_instants, "mean": mean_speed}


def check(cid: str, what: str, case: OneDofCase, quantity: str) -> dict:
    c = converge(case, MEASURES[quantity], thesis_value(case, quantity))
    e = {
        "id": cid,
        "what": what,
        "thesis": c.thesis,
        "ours": c.limit,
        "unit": "rad" if quantity == "stop" else "rad/s",
        "rel_error": abs(c.limit_error),
        "pass": c.ok(),
        "ts2_us": [round(h * 1e6, 3) for h in c.ts2_s],
        "errors": [float(x) for x in c.errors],
        "order": None if c.exact else round(c.order, 3),
        "exact": c.exact,
        "monotone": c.monotone,
    }
    tol = f"exact (all < {EXACT:g})" if c.exact else f"order 1 ± {ORDER_TOLERANCE}, falling at every step, |error at Ts2 → 0| ≤ {100 * LIMIT_TOLERANCE:g} %"
    return judge(e, "matches", tol, SOURCE)


def checks() -> list:
    return [(cid, (lambda cid=cid, w=w, c=c, q=q: check(cid, w, c, q))) for cid, w, c, q in cases()]


def plot(results: list[dict], path) -> str:
    """The convergence plot: |error| against Ts2 for every case, log-log, with its order."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 5))
    for r in results:
        if r.get("exact"):
            continue
        ax.loglog(r["ts2_us"], np.abs(r["errors"]), "o-", lw=1, label=f"{r['id']} (order {r['order']:.2f})")
    h = np.array(TS2_S) * 1e6
    ax.loglog(h, 0.02 * h / h[0], "k:", lw=0.8, label="order 1")
    ax.set_xlabel("Ts2, µs")
    ax.set_ylabel("|lockstep − closed form| / closed form")
    ax.set_title("Chapter 4: the lockstep's error against each equation as Ts2 falls", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return str(path.name)
