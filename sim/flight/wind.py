"""Wind: a mean wind (direction, log-law shear, a steady vertical part) plus gusts.

The wind acts through the vehicle's drag only: the flight loop passes the air-relative velocity
v_air = v - w (ground velocity minus wind velocity) to Quadrotor.apply, whose linear rotor drag
(linear_drag_n_per_mps, applied at the rotor hubs) then sees the airspeed instead of the ground
speed.  The controller is not told the wind: it is an unknown disturbance.

Mean wind (world frame x east, y north, z up)
    W(z)  = W20 ln(z / z0) / ln(h20 / z0)     log-law shear of MIL-F-8785C 3.7 (0 below z0);
                                               z0 = 0 switches the shear off: W(z) = W20
    w_mean = W(z) (-sin(theta), -cos(theta), 0) + (0, 0, w_vertical)
  W20 = mean_speed_mps is the mean wind at h20 = 20 ft = 6.096 m, the reference height of the
  low-altitude turbulence model; theta = direction_deg is meteorological (where the wind comes
  FROM, clockwise from north: 270 = a westerly, blowing towards +x).  Default z0 = 0.15 ft =
  0.0457 m, the specification's value for terminal flight phases (a low crop is 0.03-0.1 m), which
  gives 1.20 W20 at the 16.5 m survey altitude and 0.98 W20 at 5.5 m.

Gusts, 'dryden' (default): the Dryden form of MIL-F-8785C 3.7 / MIL-HDBK-1797, low altitude
(h < 1000 ft), in the axes of the mean wind (u along the horizontal mean wind, v horizontal to
its left, w up), as the handbook's low-altitude model aligns them:
    sigma_w = 0.1 W20,   sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4
    L_w = h,             L_u = L_v = h / (0.177 + 0.000823 h)^1.2           (h, L in feet)
  (W20 = 15 / 30 / 45 kt is the specification's light / moderate / severe turbulence; intensity_scale
  multiplies all three sigmas.)  h is the height above ground, clamped to [10, 1000] ft: the
  low-altitude form is not meant for the last 3 m (this clamp is our choice).  With the frozen-field
  hypothesis (Taylor) the spatial spectra become temporal ones at the airspeed V, here the speed
  of the vehicle relative to the MEAN wind, V = max(|v - w_mean(z)|, 1 m/s) (a hovering vehicle
  sees the field blown past at the mean wind speed; the 1 m/s floor keeps the time scales finite).
  With tau = L / V the forming filters driven by unit white noise are
    H_u(s) = sigma_u sqrt(2 tau / pi) / (1 + tau s)
    H_v(s) = sigma_v sqrt(tau / pi) (1 + sqrt(3) tau s) / (1 + tau s)^2     (H_w likewise)
  i.e. u is a first-order Gauss-Markov process (autocorrelation sigma^2 exp(-|t|/tau)) and v, w
  have autocorrelation sigma^2 (1 - |t| / (2 tau)) exp(-|t|/tau).

Exact discretisation over the physics step dt (the sampled sequence has exactly the continuous
process's covariance at the sample times, for any dt; the wind is then held over the step):
  u:   y' = a y + sqrt(1 - a^2) n,  a = exp(-dt/tau)                      (unit variance; times sigma_u)
  v,w: state x = (x1, x2) of x1'' + 2 x1' + x1 = xi(t) in time scaled by tau (x' = A0 x / tau +
       B0 xi / sqrt(tau), A0 = [[0, 1], [-1, -2]], B0 = (0, 1)), output y = x1 + sqrt(3) x2.
       Its stationary covariance P0 = I/4 does not depend on tau, so y has unit variance for every
       tau and a change of altitude or airspeed causes no variance transient.  Per step
       x' = Phi x + chol(Q) n,  Phi = exp(A0 h) = e^-h [[1 + h, h], [-h, 1 - h]],  h = dt / tau,
       Q = P0 - Phi P0 Phi^T (exact, since P0 is stationary).
  The altitude- and airspeed-dependent gust parameters (sigmas, tau) are re-evaluated every 0.1 s
  of simulated time and held in between; the filters and the mean wind W(z) are evaluated every
  physics step.

Gusts, 'gauss-markov': three independent first-order Gauss-Markov processes in world axes,
  stationary 1-sigma (gust_sigma_mps[0], gust_sigma_mps[0], gust_sigma_mps[1]) and time constant
  gust_time_constant_s, discretised exactly as u above.  'none': the mean wind alone.

All random numbers come from numpy.random.default_rng(seed), drawn in fixed blocks, so a seed gives
the same wind for the same physics step sequence.  A wind of W20 = 0 and no vertical part is
exactly (0, 0, 0) (the flight is then bit-identical to one without a wind model).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

FOOT_M = 0.3048
REFERENCE_HEIGHT_M = 20.0 * FOOT_M          # h20 of MIL-F-8785C: W20 is the wind here
TURBULENCE_MIN_HEIGHT_M = 10.0 * FOOT_M     # below this the low-altitude parameters of 10 ft are used
TURBULENCE_MAX_HEIGHT_M = 1000.0 * FOOT_M   # top of the low-altitude model
MIN_TURBULENCE_AIRSPEED_MPS = 1.0
PARAMETER_UPDATE_S = 0.1
GUST_MODELS = ("dryden", "gauss-markov", "none")
_SQRT3 = math.sqrt(3.0)
_BLOCK = 4096


@dataclass(frozen=True)
class WindParams:
    """A wind: mean (W20, direction, shear, vertical) and gusts; see the module docstring."""

    mean_speed_mps: float = 0.0          # W20: mean horizontal wind at 6.096 m (20 ft)
    direction_deg: float = 270.0         # where the wind comes from, clockwise from north (270: from the west)
    vertical_mps: float = 0.0            # steady vertical wind, + up (thermal / slope lift)
    roughness_length_m: float = 0.0457   # log-law z0 (MIL-F-8785C: 0.15 ft); 0 = no shear
    gusts: str = "dryden"                # 'dryden' | 'gauss-markov' | 'none'
    intensity_scale: float = 1.0         # dryden: multiplies sigma_u, sigma_v, sigma_w
    gust_sigma_mps: tuple[float, float] = (0.0, 0.0)  # gauss-markov: 1-sigma (horizontal per axis, vertical)
    gust_time_constant_s: float = 2.0    # gauss-markov
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("mean_speed_mps", "roughness_length_m", "intensity_scale"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"WindParams.{name} must be a finite number >= 0, got {v!r}")
        for name in ("direction_deg", "vertical_mps"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise ValueError(f"WindParams.{name} must be a finite number, got {v!r}")
        if self.roughness_length_m >= REFERENCE_HEIGHT_M:
            raise ValueError(f"WindParams.roughness_length_m must be below the {REFERENCE_HEIGHT_M:.3f} m "
                             f"reference height, got {self.roughness_length_m!r}")
        if self.gusts not in GUST_MODELS:
            raise ValueError(f"WindParams.gusts must be one of {GUST_MODELS}, got {self.gusts!r}")
        sig = self.gust_sigma_mps
        if isinstance(sig, (int, float)):
            object.__setattr__(self, "gust_sigma_mps", sig := (float(sig), float(sig)))
        if len(sig) != 2 or not all(isinstance(v, (int, float)) and math.isfinite(v) and v >= 0 for v in sig):
            raise ValueError(f"WindParams.gust_sigma_mps must be (horizontal, vertical) finite >= 0, got {sig!r}")
        object.__setattr__(self, "gust_sigma_mps", (float(sig[0]), float(sig[1])))
        t = self.gust_time_constant_s
        if not (isinstance(t, (int, float)) and math.isfinite(t) and t > 0):
            raise ValueError(f"WindParams.gust_time_constant_s must be a finite number > 0, got {t!r}")
        if not isinstance(self.seed, (int, np.integer)) or isinstance(self.seed, bool) or self.seed < 0:
            raise ValueError(f"WindParams.seed must be an integer >= 0, got {self.seed!r}")

    @property
    def downwind(self) -> tuple[float, float]:
        """Unit vector (east, north) the mean wind blows towards."""
        r = math.radians(self.direction_deg)
        return -math.sin(r), -math.cos(r)

    def mean_speed_at(self, z_m: float) -> float:
        """Mean horizontal wind speed (m/s) at height z_m above ground (log law, 0 below z0)."""
        z0 = self.roughness_length_m
        if z0 <= 0.0:
            return float(self.mean_speed_mps)
        if z_m <= z0:
            return 0.0
        return self.mean_speed_mps * math.log(z_m / z0) / math.log(REFERENCE_HEIGHT_M / z0)


def dryden_low_altitude(w20_mps: float, height_m: float) -> tuple[float, float, float, float]:
    """(sigma_u = sigma_v, sigma_w, L_u = L_v, L_w) in m/s and m, MIL-F-8785C low altitude.

    height_m is clamped to [10, 1000] ft.
    """
    h = min(max(height_m, TURBULENCE_MIN_HEIGHT_M), TURBULENCE_MAX_HEIGHT_M)
    c = 0.177 + 0.000823 * (h / FOOT_M)
    sigma_w = 0.1 * w20_mps
    return sigma_w / c ** 0.4, sigma_w, h / c ** 1.2, h


def longitudinal_step(h: float) -> tuple[float, float]:
    """(a, b): y' = a y + b n is the exact unit-variance first-order Gauss-Markov step, h = dt / tau."""
    a = math.exp(-h)
    return a, math.sqrt(max(0.0, 1.0 - a * a))


def transverse_step(h: float) -> tuple[float, float, float, float, float, float, float]:
    """(p00, p01, p10, p11, l00, l10, l11): exact step of the Dryden transverse filter, h = dt / tau.

    x' = Phi x + L n with Phi = exp(A0 h), L the lower Cholesky factor of Q = I/4 - Phi Phi^T / 4;
    the output y = x1 + sqrt(3) x2 has unit variance.
    """
    e = math.exp(-h)
    p00, p01, p10, p11 = e * (1.0 + h), e * h, -e * h, e * (1.0 - h)
    q00 = 0.25 * (1.0 - (p00 * p00 + p01 * p01))
    q01 = -0.25 * (p00 * p10 + p01 * p11)
    q11 = 0.25 * (1.0 - (p10 * p10 + p11 * p11))
    l00 = math.sqrt(max(q00, 0.0))
    l10 = q01 / l00 if l00 > 0.0 else 0.0
    l11 = math.sqrt(max(q11 - l10 * l10, 0.0))
    return p00, p01, p10, p11, l00, l10, l11


class WindModel:
    """The wind process of one flight: step() once per physics step gives the wind over that step."""

    def __init__(self, params: WindParams, dt_s: float) -> None:
        if not isinstance(params, WindParams):
            raise ValueError(f"WindModel expects WindParams, got {type(params).__name__}")
        if not (dt_s > 0 and math.isfinite(dt_s)):
            raise ValueError(f"WindModel dt_s must be > 0, got {dt_s!r}")
        self.params = params
        self.dt_s = float(dt_s)
        self._rng = np.random.default_rng(int(params.seed))
        self._normals: list[float] = []
        self._i = 0
        self._update_every = max(1, int(round(PARAMETER_UPDATE_S / self.dt_s)))
        self._k = 0                        # steps taken
        self._eu = params.downwind         # gust u axis (east, north); v axis is (-eu_y, eu_x)
        self._vz = float(params.vertical_mps)
        mode = params.gusts
        if mode == "dryden" and (params.mean_speed_mps == 0.0 or params.intensity_scale == 0.0):
            mode = "none"                  # sigma = 0.1 W20 = 0: no gusts, no random numbers
        if mode == "gauss-markov" and params.gust_sigma_mps == (0.0, 0.0):
            mode = "none"
        self.mode = mode
        self._per_step = {"dryden": 5, "gauss-markov": 3, "none": 0}[mode]
        # Filter states, stationary at the start (drawn before any step).
        init = self._rng.standard_normal(5).tolist() if self._per_step else [0.0] * 5
        self._yu = init[0]
        self._x = [0.5 * init[1], 0.5 * init[2], 0.5 * init[3], 0.5 * init[4]]  # v: x1, x2; w: x1, x2 (var 1/4)
        if mode == "gauss-markov":
            self._x = [init[1], init[2]]   # unit-variance y, z states; u state is _yu
        self.mean = (0.0, 0.0, self._vz)   # mean wind of the last step (world frame)
        self.gust = (0.0, 0.0, 0.0)        # world-frame gust of the last step
        self.velocity = (0.0, 0.0, 0.0)    # total wind of the last step (world frame)
        self.sigmas = (0.0, 0.0, 0.0)      # (sigma_u, sigma_v, sigma_w) in use
        self.time_constants = (math.inf, math.inf, math.inf)
        self._coef: tuple = ()
        self._w20 = float(params.mean_speed_mps)
        self._z0 = float(params.roughness_length_m)
        self._inv_z0 = 1.0 / self._z0 if self._z0 > 0 else 0.0
        self._inv_log_ref = 1.0 / math.log(REFERENCE_HEIGHT_M / self._z0) if self._z0 > 0 else 0.0

    # ------------------------------------------------------------------ per step
    def step(self, pos, vel) -> tuple[float, float, float]:
        """Advance one physics step at the vehicle's position and ground velocity; the wind (m/s, world)."""
        if self._k % self._update_every == 0:
            self._update(pos, vel)
        self._k += 1
        # mean wind at the vehicle's height, every step (the log law is steep near the ground)
        z = pos[2]
        if self._z0 > 0.0:
            speed = self._w20 * math.log(z * self._inv_z0) * self._inv_log_ref if z > self._z0 else 0.0
        else:
            speed = self._w20
        if speed == 0.0:
            mx = my = 0.0  # +0.0 exactly (no signed zeros from the direction)
        else:
            mx, my = speed * self._eu[0], speed * self._eu[1]
        self.mean = (mx, my, self._vz)
        mode = self.mode
        if mode == "none":
            w = self.mean
            self.velocity = w
            return w
        i = self._i
        n = self._normals
        if i + self._per_step > len(n):
            n = self._normals = self._rng.standard_normal(_BLOCK * self._per_step).tolist()
            i = 0
        c = self._coef
        x = self._x
        if mode == "dryden":
            au, bu, p00, p01, p10, p11, l00, l10, l11, q00, q01, q10, q11, m00, m10, m11, su, sw = c
            n0, n1, n2, n3, n4 = n[i], n[i + 1], n[i + 2], n[i + 3], n[i + 4]
            self._i = i + 5
            yu = self._yu = au * self._yu + bu * n0
            v1, v2, w1, w2 = x
            v1, v2 = p00 * v1 + p01 * v2 + l00 * n1, p10 * v1 + p11 * v2 + l10 * n1 + l11 * n2
            w1, w2 = q00 * w1 + q01 * w2 + m00 * n3, q10 * w1 + q11 * w2 + m10 * n3 + m11 * n4
            x[0], x[1], x[2], x[3] = v1, v2, w1, w2
            gu = su * yu
            gv = su * (v1 + _SQRT3 * v2)
            eux, euy = self._eu
            g = (gu * eux - gv * euy, gu * euy + gv * eux, sw * (w1 + _SQRT3 * w2))
        else:  # gauss-markov, world axes
            a, b, sh, sv = c
            n0, n1, n2 = n[i], n[i + 1], n[i + 2]
            self._i = i + 3
            yx = self._yu = a * self._yu + b * n0
            yy = x[0] = a * x[0] + b * n1
            yz = x[1] = a * x[1] + b * n2
            g = (sh * yx, sh * yy, sv * yz)
        self.gust = g
        w = (mx + g[0], my + g[1], self._vz + g[2])
        self.velocity = w
        return w

    def _update(self, pos, vel) -> None:
        """Re-evaluate the mean wind and the gust filters' parameters at the vehicle's state."""
        pr = self.params
        z = float(pos[2])
        if self.mode == "dryden":
            speed = pr.mean_speed_at(z)
            mx, my = speed * self._eu[0], speed * self._eu[1]
            su, sw, lu, lw = dryden_low_altitude(pr.mean_speed_mps, z)
            su *= pr.intensity_scale
            sw *= pr.intensity_scale
            ax, ay, az = vel[0] - mx, vel[1] - my, vel[2] - self._vz
            airspeed = max(math.sqrt(ax * ax + ay * ay + az * az), MIN_TURBULENCE_AIRSPEED_MPS)
            tu, tw = lu / airspeed, lw / airspeed
            au, bu = longitudinal_step(self.dt_s / tu)
            self._coef = (au, bu) + transverse_step(self.dt_s / tu) + transverse_step(self.dt_s / tw) + (su, sw)
            self.sigmas = (su, su, sw)
            self.time_constants = (tu, tu, tw)
        elif self.mode == "gauss-markov":
            sh, sv = pr.gust_sigma_mps
            tau = pr.gust_time_constant_s
            self._coef = longitudinal_step(self.dt_s / tau) + (sh, sv)
            self.sigmas = (sh, sh, sv)
            self.time_constants = (tau, tau, tau)
