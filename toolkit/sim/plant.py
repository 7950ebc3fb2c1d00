"""The friction plant: a rotary joint with bristle friction, integrated in lockstep for many joints.

Model (motor frame, positive = the direction positive torque pushes)::

    amplifier   Ta du/dt = sat(r) - u                   r: command, zero-order held per sample
    joint       J dv/dt  = u - F,   dtheta/dt = v
    friction    F = sigma0 z + sigma1 dz/dt + s_e b(v) v   (bristle model, Canudas de Wit 1995)
    bristles    dz/dt = v - alpha(z, v) sigma0 |v| z / g(v, theta)
    level       g = m(theta) s_e [Fc + (Fs - Fc) exp(-|v / vs|^delta)]

``Fs``, ``Fc`` and ``b`` take the level of the direction of motion; ``m(theta) = 1 + roughness *
rho(theta)`` is the random surface (``toolkit.sim.surface``) and ``s_e`` the per-experiment drift
(lubrication, temperature). ``alpha`` makes the bristles elasto-plastic (after Dupont et al.
2002): purely elastic below the breakaway deflection ``beta g / sigma0``, fully plastic at the
steady deflection ``g / sigma0``, a smoothstep in between, elastic while unloading. The
presliding regime is what moves the joint by a single count for the weakest pulses; below
breakaway there is true stiction (no creep).

The rig's ``friction_law = "dahl"`` replaces the bristle law by Dahl's (Dahl 1968; Canudas de
Wit et al. 1995 with a constant level): ``alpha = 1`` everywhere and ``g = m(theta) s_e Fc``, no
Stribeck term, so static friction does not enter and there is no elastic region: any load
deforms the bristles plastically and the joint creeps. The friction force is the same
expression (bristle damping and viscous friction kept from the rig).

Integration, per step ``h`` (the preset's ``integration.step``, a sub-multiple of the sample
period): the amplifier exactly (its input is held within a sample); the stiff linear part in
(v, z) by backward Euler, a 2x2 solve in closed form, with the plastic rate ``alpha sigma0 |v| /
g`` held over the step: a predictor at the start-of-step state, then a corrector with the
Stribeck level at mid-step and ``alpha`` at the predicted deflection (without it an elastic
step could overshoot the steady deflection). The Dahl law needs no corrector: its plastic rate
``sigma0 |v| / g`` depends on the state only through the speed and the surface, and backward
Euler keeps the steady deflection ``g / sigma0`` exact. Halving ``h`` changes family mean
displacements by well under 1%, and the result agrees with an adaptive stiff integrator of
``Plant.derivatives`` within half a count (``tests/test_sim_plant.py``), for both laws.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from toolkit.errors import UsageError
from toolkit.sim.rig import Rig
from toolkit.sim.surface import Surface

__all__ = ["Plant", "PlantState", "PulseRun", "encoder_reading"]


@dataclass
class PlantState:
    """The state of a batch of joints (one element per experiment or episode).

    Parameters
    ----------
    theta : ndarray
        Joint angle in the motor frame [rad].
    velocity : ndarray
        Joint velocity [rad/s].
    bristle : ndarray
        LuGre bristle deflection z [rad].
    torque : ndarray
        Amplifier output torque [N·m].
    friction_scale : ndarray
        Per-experiment friction level factor (drift) [-].
    """

    theta: np.ndarray
    velocity: np.ndarray
    bristle: np.ndarray
    torque: np.ndarray
    friction_scale: np.ndarray

    @classmethod
    def at_rest(
        cls,
        rig: Rig,
        position: np.ndarray,
        fraction: np.ndarray,
        friction_scale: np.ndarray,
    ) -> PlantState:
        """Joints at rest at encoder readings ``position``, ``fraction`` of a count past them.

        Parameters
        ----------
        rig : Rig
            The rig.
        position : ndarray of int
            Encoder readings [counts].
        fraction : ndarray
            Where within the count the joint rests, in [0, 1) [counts].
        friction_scale : ndarray
            Per-experiment friction level factor [-].
        """
        position = np.asarray(position, dtype=np.int64)
        n = position.shape[0]
        counts = position.astype(np.float64) + np.asarray(fraction, dtype=np.float64)
        theta = rig.encoder_direction * counts * rig.count_angle
        zeros = np.zeros(n)
        return cls(
            theta=theta,
            velocity=zeros.copy(),
            bristle=zeros.copy(),
            torque=zeros.copy(),
            friction_scale=np.asarray(friction_scale, dtype=np.float64).copy(),
        )

    def __len__(self) -> int:
        return int(self.theta.shape[0])

    def subset(self, index: np.ndarray) -> PlantState:
        """The joints at ``index`` (a copy).

        Parameters
        ----------
        index : ndarray of int or bool
            Which joints: integer positions or a mask over the batch.
        """
        return PlantState(
            self.theta[index],
            self.velocity[index],
            self.bristle[index],
            self.torque[index],
            self.friction_scale[index],
        )

    def assign(self, index: np.ndarray, other: PlantState) -> None:
        """Overwrite the joints at ``index`` with ``other``.

        Parameters
        ----------
        index : ndarray of int or bool
            Which joints: integer positions or a mask over the batch.
        other : PlantState
            The new states, one per joint selected by ``index``, in its order.
        """
        self.theta[index] = other.theta
        self.velocity[index] = other.velocity
        self.bristle[index] = other.bristle
        self.torque[index] = other.torque
        self.friction_scale[index] = other.friction_scale


def encoder_reading(rig: Rig, theta: np.ndarray) -> np.ndarray:
    """The encoder's reading of joint angles ``theta`` [rad]: quantised counts [counts].

    Parameters
    ----------
    rig : Rig
        The rig: its encoder resolution and counting direction.
    theta : ndarray
        Joint angles in the motor frame [rad].

    Returns
    -------
    ndarray of int64
        ``floor(encoder_direction · theta / count_angle)`` [counts].
    """
    return np.floor(rig.encoder_direction * np.asarray(theta) / rig.count_angle).astype(np.int64)


@dataclass
class PulseRun:
    """What ``run_pulses`` returns.

    Parameters
    ----------
    state : PlantState
        The state at the end (at rest, or at the horizon).
    reading : ndarray of int64
        Encoder reading at the end [counts].
    rest_time : ndarray
        Time from the pulse start at which each joint came to rest; NaN if it had not by the
        horizon [s].
    position : ndarray of int64 or None
        Encoder readings every sample period from the pulse start, shape (n, samples + 1)
        (element 0 at t = 0) [counts]; None unless requested.
    """

    state: PlantState
    reading: np.ndarray
    rest_time: np.ndarray
    position: np.ndarray | None


# Cap of the Stribeck exponent's argument: exp(-40) is below half an ulp of any friction level.
_STRIBECK_CAP = 40.0

# Rest of a Dahl joint: the remaining motion must stay within this fraction of a count [counts].
_DAHL_REST_COUNTS = 0.02
# ... and within this fraction of the lowest steady deflection g / sigma0 [-] (see _dahl_settled).
_DAHL_REST_PLASTIC = 0.25


def _bristle_step(
    z: np.ndarray,
    num0: np.ndarray,
    den0: np.ndarray,
    s0: float,
    s1: float,
    s0h_s1: float,
    h: float,
    kappa: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """One backward-Euler step of (v, z) with the plastic rate ``kappa`` held [1/s].

    Solves ``J (v1 - v0) / h = ub - s0 z1 - s1 (z1 - z0) / h - b v1`` and
    ``(z1 - z0) / h = v1 - kappa z1`` for (v1, z1); ``num0 = J v0 / h + ub``,
    ``den0 = J / h + b``.
    """
    inv_d = kappa * h
    inv_d += 1.0
    np.divide(1.0, inv_d, out=inv_d)
    a = z * inv_d
    numer = kappa * s1
    numer -= s0
    numer *= a
    numer += num0
    denom = inv_d * s0h_s1
    denom += den0
    v = np.divide(numer, denom, out=numer)
    inv_d *= h
    inv_d *= v
    inv_d += a
    return v, inv_d


class Plant:
    """The simulated joint of a rig; integrates batches of pulses in lockstep.

    Parameters
    ----------
    rig : Rig
        The rig preset.
    """

    def __init__(self, rig: Rig) -> None:
        self.rig = rig
        self.surface = Surface(rig.surface_seed, rig.correlation_length)
        # The knots padded by about the farthest a joint travels in one sample period (at four
        # times the velocity the largest torque sustains against viscous friction), so that the
        # lookup needs no modulo inside a sample; faster joints re-base more often.
        b_min = max(min(rig.viscous_friction_positive, rig.viscous_friction_negative), 1e-3)
        reach = 4.0 * rig.max_torque / b_min * rig.sample_period / self.surface.spacing
        self._pad = int(min(reach, 2**16)) + 16
        ring = np.arange(-self._pad, self.surface.count + self._pad + 1) % self.surface.count
        self._knots = self.surface.knots[ring]
        self._dknots = self.surface.knots[ring + 1] - self._knots
        h = rig.integration_step
        self._h = h
        self._n_sub = rig.substeps
        self._ea = float(np.exp(-h / rig.amplifier_time_constant))
        self._avg = float(rig.amplifier_time_constant / h * (1.0 - self._ea))
        # Rest: the largest bristle force the remaining motion can reach must stay below 90% of
        # the lowest breakaway force (Coulomb level, surface and drift at their lowest).
        self._elastic_limit = (
            0.9
            * rig.breakaway_fraction
            * min(rig.coulomb_friction_positive, rig.coulomb_friction_negative)
            * (1.0 - rig.roughness)
        )
        self._dahl = rig.friction_law == "dahl"
        # Rest of a Dahl joint: the reach of the remaining motion, a bristle deflection [rad],
        # below a fraction of a count and a fraction of the lowest steady deflection per unit
        # drift (lower Coulomb level, surface at its lowest).
        self._dahl_rest_angle = _DAHL_REST_COUNTS * rig.count_angle
        self._dahl_rest_plastic = (
            _DAHL_REST_PLASTIC
            * min(rig.coulomb_friction_positive, rig.coulomb_friction_negative)
            * (1.0 - rig.roughness)
            / rig.bristle_stiffness
        )
        self._at_rest_for_good = self._dahl_settled if self._dahl else self._elastic_for_good

    def _elastic_for_good(
        self, v: np.ndarray, z: np.ndarray, u: np.ndarray, scale: np.ndarray
    ) -> np.ndarray:
        """Whether each joint, with its command over, can only move elastically from now on.

        With no command the amplifier torque decays monotonically; the bristle force can then
        reach at most its energy bound ``sigma0 sqrt(z^2 + J v^2 / sigma0)`` plus twice the
        amplifier torque (the overshoot of a step). Below the breakaway deflection the bristle is
        elastic (alpha = 0), the motion is linear and ``theta - z`` is invariant, so the joint
        will rest at ``theta - z``.
        """
        rig = self.rig
        s0 = rig.bristle_stiffness
        reach = np.sqrt(z * z + (rig.inertia / s0) * (v * v)) * s0 + 2.0 * np.abs(u)
        return reach < self._elastic_limit * scale

    def _dahl_settled(
        self, v: np.ndarray, z: np.ndarray, u: np.ndarray, scale: np.ndarray
    ) -> np.ndarray:
        """Whether each Dahl joint, with its command over, is at rest to within a fiftieth of
        a count: its rest is then taken as ``theta - z``.

        A Dahl joint has no elastic region, so rest is a bound, not an invariant. The reach
        ``R = sqrt(z^2 + J v^2 / sigma0) + 2 |u| / sigma0`` [rad] bounds the bristle deflection
        over the remaining motion, as in :meth:`_elastic_for_good` (the energy
        ``sigma0 z^2 / 2 + J v^2 / 2`` and the overshoot of the decaying amplifier torque). The
        joint is declared at rest when ``R`` is below ``_DAHL_REST_COUNTS`` (0.02) of a count
        and below a quarter of the lowest steady deflection ``g_min / sigma0``, with
        ``g_min = s_e (1 - roughness) min(Fc)``. Why the error is bounded:

        * With ``eps = sigma0 R / g_min <= 1/4``, ``|z| < g / sigma0`` on the rest of the motion,
          so the bristle damping dissipates (``sigma1 v dz/dt >= 0``), as do the plastic rate
          and the viscous friction: once the torque has decayed the energy cannot grow, and the
          deflections ``z_k`` at the turning points (``v = 0``, energy ``sigma0 z_k^2 / 2``)
          shrink in magnitude, down to the rest at ``z = 0``.
        * ``theta - z`` moves only by the plastic rate: ``d(theta - z) = sigma0 |v| z / g dt``.
          Along a stroke with ``v > 0``, ``dz = (1 - sigma0 z / g) dtheta``, so
          ``d(theta - z) = f(z) dz`` with ``f(z) = sigma0 z / (g - sigma0 z)``; along one with
          ``v < 0``, ``d(theta - z) = f(-z) dz``: exact differentials for a level held over the
          stroke. Summed stroke by stroke, each turning point contributes
          ``±psi(|z_k|)``, ``psi(a) = integral of f(s) - f(-s) over 0..a
          <= sigma0 a^2 / (g (1 - eps^2))``, with ``+`` where ``v`` turns negative and ``-``
          where it turns positive: an alternating series of shrinking terms, at most its first,
          ``psi(R)``. With the first partial stroke (at most ``sigma0 R^2 / (2 g (1 - eps))``)
          the change of ``theta - z`` until rest is at most
          ``3 sigma0 R^2 / (2 g_min (1 - eps)) = 1.5 eps R / (1 - eps) <= R / 2``.

        So the joint rests within ``R / 2``, a hundredth of a count, of ``theta - z``, and the
        encoder reading at rest is that of ``theta - z`` unless this lies within a hundredth of
        a count of a count boundary. Two approximations remain, both of relative order well
        below one: the amplifier's share of ``R`` is the bound of a linear spring's response to
        the decaying torque (the near-linear regime ``eps <= 1/4``, as for
        :meth:`_elastic_for_good`), and the surface level varies by up to ``roughness`` over the
        strokes, which are a fraction of a count long.

        Parameters
        ----------
        v, z, u, scale : ndarray
            Velocity [rad/s], bristle deflection [rad], amplifier output [N·m] and friction
            drift factor [-] of each joint.
        """
        s0 = self.rig.bristle_stiffness
        reach = np.sqrt(z * z + (self.rig.inertia / s0) * (v * v)) + (2.0 / s0) * np.abs(u)
        return reach < np.minimum(self._dahl_rest_angle, self._dahl_rest_plastic * scale)

    def saturate(self, torque: np.ndarray) -> np.ndarray:
        """Commands clipped to the amplifier's saturation ±``max_torque`` [N·m].

        Parameters
        ----------
        torque : ndarray
            Commanded torque [N·m].
        """
        m = self.rig.max_torque
        return np.clip(torque, -m, m)

    def run_pulses(
        self,
        state: PlantState,
        torque: np.ndarray,
        lengths: np.ndarray,
        *,
        horizon: float,
        record_samples: int = 0,
        progress: Callable[[int, int], None] | None = None,
    ) -> PulseRun:
        """Apply one pulse to each joint and integrate until every joint is at rest.

        This is the one code path of the simulator: campaigns and closed-loop episodes both call
        it. The joints advance together; a joint whose pulse is over and which can only move
        elastically from then on (a Dahl joint: whose remaining motion is bounded within a
        fiftieth of a count, :meth:`_dahl_settled`) is set to the rest it will reach (bristle
        relaxed, amplifier off) and no longer integrated.

        Parameters
        ----------
        state : PlantState
            Initial state, n joints; not modified.
        torque : ndarray, shape (n, m)
            Commanded torque per sample period, zero-order held, row i valid for its first
            ``lengths[i]`` samples and zero afterwards [N·m]. Saturated at the rig's maximum.
        lengths : ndarray of int, shape (n,)
            Number of samples of each pulse [-].
        horizon : float
            Integrate at most this long after the pulse start [s].
        record_samples : int
            If positive, record the encoder reading every sample period for this many periods.
        progress : callable(done, total), optional
            Called as joints come to rest.

        Returns
        -------
        PulseRun
        """
        rig = self.rig
        n = len(state)
        torque = np.asarray(torque, dtype=np.float64)
        if torque.ndim != 2 or torque.shape[0] != n:
            raise UsageError(f"torque must have shape ({n}, samples), got {torque.shape}")
        lengths = np.asarray(lengths, dtype=np.int64)
        m = torque.shape[1]
        if lengths.shape != (n,) or (lengths < 0).any() or (lengths > m).any():
            raise UsageError("pulse lengths must be between 0 and the torque matrix width")
        cols = np.arange(m)
        commands = np.where(cols[None, :] < lengths[:, None], self.saturate(torque), 0.0)
        total = max(1, round(horizon / rig.sample_period))

        theta = state.theta.copy()
        v = state.velocity.copy()
        z = state.bristle.copy()
        u = state.torque.copy()
        scale = state.friction_scale.copy()
        out = PlantState(theta.copy(), v.copy(), z.copy(), u.copy(), scale.copy())
        rest_time = np.full(n, np.nan)
        position = None
        if record_samples > 0:
            position = np.empty((n, record_samples + 1), dtype=np.int64)
            position[:, 0] = encoder_reading(rig, theta)
        active = np.arange(n)
        done = 0
        for k in range(total):
            if active.size == 0:
                break
            r = commands[active, k] if k < m else np.zeros(active.size)
            theta, v, z, u = self.integrate_sample(theta, v, z, u, scale, r)
            t_end = (k + 1) * rig.sample_period
            if position is not None and k + 1 <= record_samples:
                position[active, k + 1] = encoder_reading(rig, theta)
            resting = (lengths[active] <= k + 1) & self._at_rest_for_good(v, z, u, scale)
            if resting.any():
                # Only elastic motion remains: z - theta is invariant while the bristle stays
                # elastic, so the joint comes to rest where the bristle is relaxed (a Dahl
                # joint: to within a fiftieth of a count of it).
                theta = np.where(resting, theta - z, theta)
                v = np.where(resting, 0.0, v)
                z = np.where(resting, 0.0, z)
                u = np.where(resting, 0.0, u)
            if resting.any() or k == total - 1:
                if k == total - 1:
                    leave = np.ones(active.size, dtype=bool)
                else:
                    leave = resting
                idx = active[leave]
                out.theta[idx] = theta[leave]
                out.velocity[idx] = v[leave]
                out.bristle[idx] = z[leave]
                out.torque[idx] = u[leave]
                rest_time[active[resting]] = t_end
                if position is not None and k + 1 < record_samples:
                    position[idx, k + 2 :] = encoder_reading(rig, theta[leave])[:, None]
                keep = ~leave
                active = active[keep]
                theta, v, z, u, scale = theta[keep], v[keep], z[keep], u[keep], scale[keep]
                done += int(leave.sum())
                if progress is not None:
                    progress(done, n)
        return PulseRun(
            state=out,
            reading=encoder_reading(rig, out.theta),
            rest_time=rest_time,
            position=position,
        )

    def derivatives(self, y: np.ndarray, command: float, friction_scale: float) -> np.ndarray:
        """Right-hand side of the continuous-time model for one joint (reference integrators).

        The same equations as the batched integrator, without its discretisation, for the rig's
        friction law: for checking it against ``scipy.integrate.solve_ivp`` and for the
        benchmark's baseline.

        Parameters
        ----------
        y : ndarray, shape (4,)
            State: angle [rad], velocity [rad/s], bristle deflection [rad], amplifier torque
            [N·m].
        command : float
            Commanded torque, held [N·m]; saturated here.
        friction_scale : float
            The experiment's friction drift factor [-].

        Returns
        -------
        ndarray, shape (4,)
            Time derivatives [rad/s, rad/s², rad/s, N·m/s].
        """
        rig = self.rig
        theta, v, z, u = (float(q) for q in y)
        r = min(max(command, -rig.max_torque), rig.max_torque)
        sign = math.copysign(1.0, v)
        positive = sign > 0.0
        fs = rig.static_friction_positive if positive else rig.static_friction_negative
        fc = rig.coulomb_friction_positive if positive else rig.coulomb_friction_negative
        b = rig.viscous_friction_positive if positive else rig.viscous_friction_negative
        rho = float(self.surface(np.array([theta]))[0])
        if self._dahl:
            # Dahl: the Coulomb level only, plastic everywhere (alpha = 1).
            g = friction_scale * (1.0 + rig.roughness * rho) * fc
            alpha = 1.0
        else:
            w = abs(v / rig.stribeck_velocity)
            g = (
                friction_scale
                * (1.0 + rig.roughness * rho)
                * (fc + (fs - fc) * math.exp(-(w**rig.stribeck_exponent)))
            )
        zr = z * rig.bristle_stiffness / g
        if not self._dahl:
            t = (zr * sign - rig.breakaway_fraction) / (1.0 - rig.breakaway_fraction)
            t = min(max(t, 0.0), 1.0)
            alpha = t * t * (3.0 - 2.0 * t)
        dz = v - alpha * abs(v) * zr
        friction = rig.bristle_stiffness * z + rig.bristle_damping * dz + friction_scale * b * v
        return np.array(
            [v, (u - friction) / rig.inertia, dz, (r - u) / rig.amplifier_time_constant]
        )

    def integrate_sample(
        self,
        theta: np.ndarray,
        v: np.ndarray,
        z: np.ndarray,
        u: np.ndarray,
        scale: np.ndarray,
        r: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Integrate one sample period with the command ``r`` held [N·m].

        The per-sample step of the plant, public for controllers that close a loop at the sample
        period (the PID baseline of ``toolkit.sim.pid``); :meth:`run_pulses` is built on it.

        Parameters
        ----------
        theta, v, z, u : ndarray
            Joint angle [rad], velocity [rad/s], bristle deflection [rad] and amplifier output
            [N·m] of each experiment at the start of the sample.
        scale : ndarray
            Per-experiment friction drift factor [-].
        r : ndarray
            Commanded torque held over the sample [N·m].

        Returns
        -------
        tuple of ndarray
            theta, v, z, u at the end of the sample.

        Written for speed: in-place numpy operations, direction-dependent levels selected by
        arithmetic on the sign of v, and the surface looked up in a table padded so that no
        modulo is needed within a sample. The friction law is chosen once per call.
        """
        if self._dahl:
            return self._integrate_dahl(theta, v, z, u, scale, r)
        rig = self.rig
        h = self._h
        ea, avg = self._ea, self._avg
        s0, s1 = rig.bristle_stiffness, rig.bristle_damping
        delta = rig.stribeck_exponent
        inv_vs = 1.0 / rig.stribeck_velocity
        beta = rig.breakaway_fraction
        inv_span = 1.0 / (1.0 - beta)
        j_h = rig.inertia / h
        s0h_s1 = s0 * h + s1
        fc_p, fc_n = rig.coulomb_friction_positive, rig.coulomb_friction_negative
        dfs_p = rig.static_friction_positive - fc_p
        dfs_n = rig.static_friction_negative - fc_n
        b_p, b_n = rig.viscous_friction_positive, rig.viscous_friction_negative
        # Direction-dependent levels as mean + half-difference times the sign of v.
        fc_mid, fc_half = 0.5 * (fc_p + fc_n), 0.5 * (fc_p - fc_n)
        dfs_mid, dfs_half = 0.5 * (dfs_p + dfs_n), 0.5 * (dfs_p - dfs_n)
        den_mid = scale * (0.5 * (b_p + b_n)) + j_h
        den_half = scale * (0.5 * (b_p - b_n))
        scale_rough = scale * rig.roughness
        surf = self.surface
        inv_spacing = 1.0 / surf.spacing
        n_sub = self._n_sub
        rebase = self._rebase_steps(theta, v, u, r)
        base = offset = theta
        for step in range(n_sub):
            if step in rebase:
                base = np.floor(theta * inv_spacing)
                offset = np.remainder(base.astype(np.int64), surf.count) + self._pad
            # Amplifier: exact first-order response to a held command; ub is its step mean.
            du = u - r
            ub = du * avg
            ub += r
            u = du * ea
            u += r
            sign = np.copysign(1.0, v)
            speed = np.abs(v)
            level = self._level(theta, v, base, offset, scale, scale_rough)
            fc = sign * fc_half
            fc += fc_mid
            dfs = sign * dfs_half
            dfs += dfs_mid
            den0 = sign * den_half
            den0 += den_mid
            num0 = v * j_h
            num0 += ub
            # Predictor with the friction state at the start of the step; corrector with the
            # Stribeck level at mid-step and the plastic fraction at the predicted deflection.
            v_new, z_new = v, z
            for corrector in (False, True):
                if corrector:
                    w = v + v_new
                    w *= 0.5 * inv_vs
                else:
                    w = v * inv_vs
                if delta == 2.0:
                    w *= w
                else:
                    np.abs(w, out=w)
                    w **= delta
                # exp(-40) is below half an ulp of the Coulomb level: capping the argument
                # changes no result and avoids numpy's slow underflow path.
                w *= -1.0
                np.maximum(w, -_STRIBECK_CAP, out=w)
                np.exp(w, out=w)
                w *= dfs
                w += fc
                w *= level
                s0_g = np.divide(s0, w, out=w)
                # Plastic fraction: smoothstep of the deflection along v relative to the
                # steady one, from beta to 1; zero when unloading (z against v).
                t = z_new * s0_g
                t *= sign
                t -= beta
                t *= inv_span
                np.maximum(t, 0.0, out=t)
                np.minimum(t, 1.0, out=t)
                alpha = t * -2.0
                alpha += 3.0
                alpha *= t
                alpha *= t
                kappa = s0_g
                kappa *= speed
                kappa *= alpha
                v_new, z_new = _bristle_step(z, num0, den0, s0, s1, s0h_s1, h, kappa)
            v, z = v_new, z_new
            theta = v * h + theta
        return theta, v, z, u

    def _rebase_steps(
        self, theta: np.ndarray, v: np.ndarray, u: np.ndarray, r: np.ndarray
    ) -> set[int]:
        """The integration steps of a sample at which the surface lookup is re-based.

        Knot indices are relative to where each joint stands at a re-basing; re-based often
        enough that no joint can travel beyond the padding of the table in between (bound: its
        speed plus the acceleration the torques could give it alone).

        Parameters
        ----------
        theta, v, u, r : ndarray
            Angle [rad], velocity [rad/s], amplifier output [N·m] and command [N·m] at the
            start of the sample.
        """
        rig = self.rig
        n_sub = self._n_sub
        if theta.size:
            accel = (float(np.abs(r).max()) + float(np.abs(u).max())) / rig.inertia
            travel = float(np.abs(v).max()) * rig.sample_period + accel * rig.sample_period**2
            chunks = min(n_sub, 1 + int(travel * (1.0 / self.surface.spacing) / (self._pad - 4)))
        else:
            chunks = 1
        return {round(k * n_sub / chunks) for k in range(chunks)}

    def _level(
        self,
        theta: np.ndarray,
        v: np.ndarray,
        base: np.ndarray,
        offset: np.ndarray,
        scale: np.ndarray,
        scale_rough: np.ndarray,
    ) -> np.ndarray:
        """The friction level factor ``s_e m(theta)`` at the mid-step position [-].

        The random surface is a smoothstep between knots, looked up relative to the knot
        ``base`` (table row ``offset``) of the last re-basing.

        Parameters
        ----------
        theta, v : ndarray
            Angle [rad] and velocity [rad/s] at the start of the step.
        base, offset : ndarray
            Knot index of each joint at the last re-basing [-], and its row in the padded table.
        scale, scale_rough : ndarray
            Drift factor ``s_e`` and ``s_e`` times the roughness [-].
        """
        x = v * (0.5 * self._h)
        x += theta
        x *= 1.0 / self.surface.spacing
        x -= base
        i = np.floor(x)
        x -= i
        idx = i.astype(np.int64)
        idx += offset
        rho = self._dknots[idx]
        smooth = x * -2.0
        smooth += 3.0
        smooth *= x
        smooth *= x
        rho *= smooth
        rho += self._knots[idx]
        level = rho * scale_rough
        level += scale
        return level

    def _integrate_dahl(
        self,
        theta: np.ndarray,
        v: np.ndarray,
        z: np.ndarray,
        u: np.ndarray,
        scale: np.ndarray,
        r: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`integrate_sample` for the Dahl law: plastic rate ``sigma0 |v| / g``,
        ``g = s_e m(theta) Fc``.

        One backward-Euler step of (v, z) per integration step with the rate at the start-of-step
        speed and the mid-step surface; no corrector (no Stribeck level, no elastic region).

        Parameters
        ----------
        theta, v, z, u : ndarray
            Joint angle [rad], velocity [rad/s], bristle deflection [rad] and amplifier output
            [N·m] at the start of the sample.
        scale : ndarray
            Per-experiment friction drift factor [-].
        r : ndarray
            Commanded torque held over the sample [N·m].
        """
        rig = self.rig
        h = self._h
        ea, avg = self._ea, self._avg
        s0, s1 = rig.bristle_stiffness, rig.bristle_damping
        j_h = rig.inertia / h
        s0h_s1 = s0 * h + s1
        fc_p, fc_n = rig.coulomb_friction_positive, rig.coulomb_friction_negative
        b_p, b_n = rig.viscous_friction_positive, rig.viscous_friction_negative
        # Direction-dependent levels as mean + half-difference times the sign of v.
        fc_mid, fc_half = 0.5 * (fc_p + fc_n), 0.5 * (fc_p - fc_n)
        den_mid = scale * (0.5 * (b_p + b_n)) + j_h
        den_half = scale * (0.5 * (b_p - b_n))
        scale_rough = scale * rig.roughness
        surf = self.surface
        inv_spacing = 1.0 / surf.spacing
        rebase = self._rebase_steps(theta, v, u, r)
        base = offset = theta
        for step in range(self._n_sub):
            if step in rebase:
                base = np.floor(theta * inv_spacing)
                offset = np.remainder(base.astype(np.int64), surf.count) + self._pad
            du = u - r
            ub = du * avg
            ub += r
            u = du * ea
            u += r
            sign = np.copysign(1.0, v)
            level = self._level(theta, v, base, offset, scale, scale_rough)
            fc = sign * fc_half
            fc += fc_mid
            level *= fc
            # kappa = sigma0 |v| / g
            kappa = np.abs(v)
            kappa *= s0
            kappa /= level
            den0 = sign * den_half
            den0 += den_mid
            num0 = v * j_h
            num0 += ub
            v, z = _bristle_step(z, num0, den0, s0, s1, s0h_s1, h, kappa)
            theta = v * h + theta
        return theta, v, z, u
