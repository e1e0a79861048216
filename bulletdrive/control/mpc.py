"""Model predictive lateral control with CasADi.

Life cycle (do-mpc style): the frozen :class:`MPCConfig` is given at construction, :meth:`MPCController.setup`
builds the quadratic program once (called by the constructor), and every :meth:`update` fills in the numbers
and solves warm.

Prediction model: the linear error dynamics of :mod:`bulletdrive.control.lateral_model` (dynamic or kinematic
bicycle along the path, with the steering actuator lag as a state) at the current speed, discretised exactly
with the control step of the horizon; the path curvature enters as a known disturbance sampled along the
perceived path at the distances the car will have travelled. Latency: the path is moved to the current time by
odometry (see :mod:`bulletdrive.control.path_hold`) and the error state is propagated over ``latency_s``
(actuation delay) with the last command before solving.

QP (condensed: the decision variables are the N steering commands u_k):
    min Σ_k w_k [q_y e_y² + q_ẏ ė_y² + q_ψ (e_ψ − e_ψ,ss(κ_k))² + q_ψ̇ ė_ψ²]
          + Σ_k r (u_k − δ_ss(κ_k))² + r_rate ((u_k − u_{k−1})/dt)²
    s.t.  |u_k| ≤ δ_max,   |u_k − u_{k−1}| ≤ δ̇_max dt   (u_{−1}: the previous command, over the control step)
where (e_ψ,ss, δ_ss) is the steady-state cornering solution per unit curvature, so a constant curve is
tracked with zero lateral error. The QP is solved by ``qrqp`` (active set, exact) or ``osqp``. A failed or
non-finite solve never reaches the actuator: the previous plan, shifted to the current time, is used instead
and counted in ``fallbacks``.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, Literal

import casadi as ca
import numpy as np

from bulletdrive.config import check_ranges
from bulletdrive.control.base import LateralController, register_controller
from bulletdrive.control.lateral_model import (NX, ModelKind, continuous_matrices, discretize, measured_state,
                                               propagate, steady_state_per_curvature)
from bulletdrive.control.path_hold import LocalPath, PathHoldConfig
from bulletdrive.types import VehicleParams, VehicleState


MAX_HORIZON_STEPS = 200
"""Most prediction steps (``horizon_s / dt_s``) an MPC preset may ask for [steps]."""


@dataclass(frozen=True)
class MPCConfig:
    """Settings of the MPC lateral controller (fixed once the problem is set up)."""

    model: ModelKind = "dynamic"
    """Prediction model: ``dynamic`` (linear tyres) or ``kinematic`` bicycle error dynamics."""
    horizon_s: float = 1.5
    """Prediction horizon [s]."""
    dt_s: float = 0.05
    """Step of the prediction grid [s]; N = horizon_s / dt_s steps."""
    q_lateral: float = 20.0
    """Weight on the lateral error e_y [1/m^2]."""
    q_lateral_rate: float = 1.0
    """Weight on the lateral error rate ė_y [s^2/m^2]."""
    q_heading: float = 5.0
    """Weight on the heading error deviation from its steady-state value [1/rad^2]."""
    q_heading_rate: float = 0.5
    """Weight on the heading error rate ė_ψ [s^2/rad^2]."""
    r_steer: float = 1.0
    """Weight on the steering deviation from the curvature feedforward [1/rad^2]."""
    r_steer_rate: float = 2.0
    """Weight on the commanded steering rate [s^2/rad^2]."""
    terminal_weight: float = 5.0
    """Multiplier of the state cost at the last step of the horizon [-]."""
    steer_limit_rad: float = 0.0
    """Bound on the commanded road-wheel angle [rad]; 0 means the vehicle's ``steer_max_rad``."""
    steer_rate_limit_radps: float = 0.0
    """Bound on the commanded steering rate [rad/s]; 0 means the vehicle's ``steer_rate_max_radps``."""
    latency_s: float = 0.0
    """Actuation delay compensated by propagating the error state before solving [s]."""
    v_min_mps: float = 3.0
    """Speed floor of the prediction model [m/s]."""
    speed_quantum_mps: float = 0.05
    """The model and QP matrices are rebuilt per speed bucket of this width and cached (0: every step)
    [m/s]."""
    solver: Literal["qrqp", "daqp", "qpoases", "osqp", "proxqp"] = "daqp"
    """CasADi conic solver plugin (dense active-set ``qrqp``/``daqp``/``qpoases`` give exact solutions)."""
    max_iter: int = 100
    """Iteration limit of the QP solver (a solve hitting it counts as failed)."""

    def __post_init__(self) -> None:
        inf = math.inf
        check_ranges(self, {"horizon_s": (1e-3, 60.0), "dt_s": (1e-3, 60.0), "q_lateral": (0, inf),
                            "q_lateral_rate": (0, inf), "q_heading": (0, inf), "q_heading_rate": (0, inf),
                            "r_steer": (0, inf), "r_steer_rate": (0, inf), "terminal_weight": (0, inf),
                            "steer_limit_rad": (0, 1.5), "steer_rate_limit_radps": (0, 100.0),
                            "latency_s": (0, 1.0), "v_min_mps": (0, 100.0), "speed_quantum_mps": (0, 100.0),
                            "max_iter": (1, 100_000)})
        if not (0.0 < self.dt_s <= self.horizon_s):
            raise ValueError("need 0 < dt_s <= horizon_s")
        if self.horizon_s / self.dt_s > MAX_HORIZON_STEPS + 0.5:
            raise ValueError(f"horizon_s / dt_s = {self.horizon_s / self.dt_s:.0f} steps; at most "
                             f"{MAX_HORIZON_STEPS} are allowed (the QP grows with the square of the steps)")
        if min(self.q_lateral, self.q_lateral_rate, self.q_heading, self.q_heading_rate, self.r_steer,
               self.r_steer_rate, self.terminal_weight) < 0:
            raise ValueError("weights must be >= 0")
        if self.r_steer + self.r_steer_rate <= 0:
            raise ValueError("r_steer + r_steer_rate must be > 0 (the QP must be strictly convex)")

    @property
    def n_steps(self) -> int:
        return max(1, int(round(self.horizon_s / self.dt_s)))


@register_controller("mpc", MPCConfig)
class MPCController(LateralController):
    """CasADi MPC on the linear lateral error model (see the module docstring)."""

    def __init__(self, params: VehicleParams, config: MPCConfig = MPCConfig(),
                 hold: PathHoldConfig = PathHoldConfig()) -> None:
        self.config = config
        self._solver: ca.Function | None = None
        self._cache: dict[Any, _SpeedModel] = {}
        super().__init__(params, hold)
        lim = config.steer_limit_rad or params.steer_max_rad
        rate = config.steer_rate_limit_radps or params.steer_rate_max_radps
        self.set_limits(lim, rate)
        self.setup()

    # -- problem construction (once) -------------------------------------------------------------------------
    def setup(self) -> None:
        """Build the condensed QP and the solver. Idempotent; called by the constructor."""
        if self._solver is not None:
            return
        cfg, N = self.config, self.config.n_steps
        Ad = ca.SX.sym("Ad", NX, NX)
        Bd = ca.SX.sym("Bd", NX)
        Ed = ca.SX.sym("Ed", NX)
        x0 = ca.SX.sym("x0", NX)
        kap = ca.SX.sym("kap", N + 1)
        ce2 = ca.SX.sym("ce2")
        cdel = ca.SX.sym("cdel")
        u_prev = ca.SX.sym("u_prev")
        u = ca.SX.sym("u", N)
        q = [cfg.q_lateral, cfg.q_lateral_rate, cfg.q_heading, cfg.q_heading_rate]
        x, cost, last = x0, 0, u_prev
        for k in range(N):
            x = ca.mtimes(Ad, x) + Bd * u[k] + Ed * kap[k]
            w = cfg.terminal_weight if k == N - 1 else 1.0
            ref = [0, 0, ce2 * kap[k + 1], 0]
            cost += w * sum(q[i] * (x[i] - ref[i]) ** 2 for i in range(4))
            cost += cfg.r_steer * (u[k] - cdel * kap[k]) ** 2
            cost += cfg.r_steer_rate * ((u[k] - last) / cfg.dt_s) ** 2
            last = u[k]
        H, grad = ca.hessian(cost, u)
        g = ca.substitute(grad, u, ca.DM.zeros(N))
        # g is linear in (x0, κ, u_prev): keep its Jacobians, so each step only needs a small mat-vec and the
        # expensive part (H and the Jacobians, all functions of the speed) is cached per speed bucket.
        self._qp_mats = ca.Function(
            "mpc_qp_mats", [Ad, Bd, Ed, ce2, cdel],
            [ca.densify(H), ca.densify(ca.jacobian(g, x0)), ca.densify(ca.jacobian(g, kap)),
             ca.densify(ca.jacobian(g, u_prev))])
        D = np.eye(N) - np.eye(N, k=-1)  # rows: u_0 ; u_k - u_{k-1}
        self._A = ca.DM(D)
        h_sp = ca.Sparsity.dense(N, N)
        opts = _solver_options(cfg)
        self._solver = ca.conic("mpc_qp", cfg.solver, {"h": h_sp, "a": self._A.sparsity()}, opts)
        self._N = N

    def _reset(self) -> None:
        N = self.config.n_steps
        self._plan = np.zeros(N)
        self._plan_t = math.nan
        self._have_plan = False
        self.fallbacks = 0
        self.solves = 0

    def _model(self, v: float) -> _SpeedModel:
        """The prediction model and QP matrices at the speed bucket of ``v`` (cached)."""
        cfg = self.config
        q = cfg.speed_quantum_mps
        key = int(round(v / q)) if q > 0 else v
        m = self._cache.get(key)
        if m is None:
            vq = key * q if q > 0 else v
            A, B, E = continuous_matrices(vq, self.params, cfg.model, cfg.v_min_mps)
            Ad, Bd, Ed = discretize(A, B, E, cfg.dt_s)
            ce2, cdel = steady_state_per_curvature(vq, self.params, cfg.model, cfg.v_min_mps)
            H, gx, gk, gu = self._qp_mats(Ad, Bd, Ed, ce2, cdel)
            m = _SpeedModel(v=vq, ce2=ce2, cdel=cdel, H=H, gx=np.asarray(gx), gk=np.asarray(gk),
                            gu=np.asarray(gu).ravel())
            if len(self._cache) >= 512:
                self._cache.pop(next(iter(self._cache)))
            self._cache[key] = m
        return m

    # -- one step --------------------------------------------------------------------------------------------
    def _control(self, state: VehicleState, path: LocalPath, dt: float) -> tuple[float, dict[str, Any]]:
        cfg, N = self.config, self._N
        t0 = time.perf_counter()
        v = max(state.vx, cfg.v_min_mps)
        m = self._model(v)
        s_grid = v * cfg.dt_s * np.arange(N + 1) + v * cfg.latency_s
        kap = path.curvature_at(s_grid)
        x = measured_state(path.e_y, path.e_psi, path.kappa0, state.vx, state.vy, state.yaw_rate, state.steer,
                           cfg.model)
        if cfg.latency_s > 0:
            x = propagate(x, self.last_steer, path.kappa0, v, cfg.latency_s, self.params, cfg.model,
                          cfg.v_min_mps)
        u, ok, status, iters = self._solve(m, x, kap, dt)
        solve_ms = (time.perf_counter() - t0) * 1e3
        self.solves += 1
        if ok:
            self._plan, self._plan_t, self._have_plan = u, state.t, True
            steer = float(u[0])
        else:
            self.fallbacks += 1
            steer = self._fallback(state.t)
        rec = {"solve_ms": solve_ms, "solver_status": status, "solver_iter": iters, "fallback": not ok,
               "fallbacks": self.fallbacks, "steer_ff": float(m.cdel * path.kappa0)}
        return steer, rec

    def _solve(self, m: _SpeedModel, x: np.ndarray, kap: np.ndarray, dt: float
               ) -> tuple[np.ndarray, bool, str, int]:
        """Solve the QP for error state ``x`` and curvature samples ``kap``; (u, success, status, iters)."""
        N = self._N
        u_prev = self.last_steer
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(kap)) and math.isfinite(u_prev)):
            return np.zeros(N), False, "non-finite input", 0
        g = m.gx @ x + m.gk @ kap + m.gu * u_prev
        umax = self._steer_max
        rate = self._rate_max * self.config.dt_s
        lba = np.full(N, -rate)
        uba = np.full(N, rate)
        lba[0] = max(u_prev - self._rate_max * dt, -umax)
        uba[0] = min(u_prev + self._rate_max * dt, umax)
        x0 = self._plan if self._have_plan else np.full(N, u_prev)
        try:
            sol = self._solver(h=m.H, g=g, a=self._A, lba=lba, uba=uba, lbx=-umax, ubx=umax, x0=x0)
            stats = self._solver.stats()
        except RuntimeError as e:  # CasADi may raise on internal errors even with error_on_fail=False
            return np.zeros(N), False, f"error: {e}".splitlines()[0][:80], 0
        u = np.asarray(sol["x"]).ravel()
        ok = bool(stats.get("success", False)) and bool(np.all(np.isfinite(u)))
        return u, ok, str(stats.get("return_status", "")), int(stats.get("iter_count", 0) or 0)

    def _fallback(self, t: float) -> float:
        """The previous plan shifted to time ``t``; the last command if there is none."""
        if not self._have_plan:
            return self.last_steer
        k = int(math.floor((t - self._plan_t) / self.config.dt_s + 1e-9))
        return float(self._plan[min(max(k, 0), self._N - 1)])


@dataclass(frozen=True)
class _SpeedModel:
    """QP matrices of one speed bucket: H and the Jacobians of the linear term g = gx x0 + gk κ + gu u0."""

    v: float
    ce2: float
    cdel: float
    H: Any
    gx: np.ndarray
    gk: np.ndarray
    gu: np.ndarray


def _solver_options(cfg: MPCConfig) -> dict[str, Any]:
    """Quiet, non-throwing options of the chosen conic plugin."""
    if cfg.solver == "qrqp":
        return {"print_iter": False, "print_header": False, "print_info": False, "error_on_fail": False,
                "max_iter": cfg.max_iter}
    if cfg.solver == "osqp":
        return {"error_on_fail": False, "osqp": {"verbose": False, "eps_abs": 1e-8, "eps_rel": 1e-8,
                                                  "max_iter": cfg.max_iter * 40, "polish": True}}
    if cfg.solver == "qpoases":
        return {"error_on_fail": False, "printLevel": "none", "sparse": False, "nWSR": cfg.max_iter}
    if cfg.solver == "daqp":
        return {"error_on_fail": False, "daqp": {"iter_limit": cfg.max_iter}}
    return {"error_on_fail": False}
