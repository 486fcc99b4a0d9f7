"""Undeclared rate shifts: a persistent log-rate level that a detected change moves (issue 39).

``estimator.shift`` (:class:`~app.estimation.estimator_config.ShiftConfig`): a creation default of a new
``coupling_aware`` component with independent priors (defaults version 2), asked for otherwise; with
it unset nothing here runs and every result is what it was.  docs/estimation.md "Undeclared shifts" gives the
measurements behind the design.

Every particle carries a *shift level* ``ℓ_i`` (the cloud extra ``shift``, resampled with it):
a log-rate change that, once it happened, holds.  It enters the transition exactly as a declared
load does (SPEC §7.1, §7.3): beside u, with the deterministic increment ``g`` that recursive EM
sees multiplied by e^ℓ, so the coupling disturbance u is left to what neither the loads nor the
detected shifts explain; the RUL holds it (a level of :class:`~app.estimation.rul.forecast.DisturbanceForecast`).
Two ways of moving it:

``cusum``
    A two-sided CUSUM on the standardised innovations.  At reading k the predicted crack has mean
    μ_k and sd σ_a,k (the cloud after the transition, with the weights it carried into the step),
    the reading y_k noise sd σ_k, and the mean predicted growth since the previous reading is g_k.
    A change of the log rate by ±δ (``detect_log_ratio``) would have moved the prediction by
    m_k± = g_k·(e^{±δ} − 1), so with e_k = y_k − μ_k and S_k² = σ_a,k² + σ_k² the log-likelihood
    ratio of the reading is λ_k± = (e_k·m_k± − m_k±²/2)/S_k², and
    C_k± = max(0, C_{k−1}± + λ_k±).  A side past ``threshold`` h is a detection (Wald: under no
    change the run length to a false alarm is at least about e^h readings).  The change is placed
    after the last reading at which that side stood at 0; the size, from the readings since then,
    is the least-squares β̂ = Σ e_j g_j/S_j² / Σ g_j²/S_j² of e_j ≈ β·g_j, ratio 1 + β̂ (an interval
    from its standard error).  On a detection a share ``jump_fraction`` of the particles (the first
    of a uniform draw below it) get ℓ_i += ln(1 + β̂) + ``jump_sd``·z, the rest keep theirs, so the
    next readings choose between the old rate and the new one; both sides restart at 0.  Before a
    first detection every level is 0 and the filter is exactly the one without the option.
``jump`` (the default mode)
    A heavier-tailed transition for the level: at every reading each particle's level jumps with
    probability ``jump_probability`` by ``jump_sd``·z (a mixture of "no change" and a broad jump).
    With a ``jump_gate`` (what a new component gets) the level may jump only while the gate is open:
    the two-sided CUSUM above, against a change of ±``gate_log_ratio``, opens it past ``jump_gate``
    and closes it when both sides are back at 0.  Until it first opens no level moves and no random
    number is drawn for it, so the filter is the one without the option bit for bit; the readings of
    a broad prior early in life, whose predictive spread is wide, rarely open it, and so leave the
    rate to the Paris constants they should teach (the ungated jumps took part of it up there).
    The event rule reads the posterior and never moves a particle.  Its statistic is the log-rate
    offset a particle carries beyond the Paris law, t_i = ℓ_i + u_i (the level and the disturbance
    of the step: a change that recursive EM or the disturbance took up is still a change), against
    a reference t_ref (0 at the start).  An event is the posterior probability that t − t_ref passes
    δ (``detect_log_ratio``) in one direction staying above ``detect_probability`` on
    ``detect_readings`` consecutive readings.  Its size is the posterior of t − t_ref among the
    particles past δ (weighted median and 5–95 % quantiles).  Its change interval is the gaps those
    particles jumped in since the last event (5 % quantile of the starts, 95 % of the ends), widened by
    one reading on either side (the gap holding a step has only part of its cycles at the new rate, so
    the particles that carry it often jump a gap late, sometimes early) and starting no later than the
    evidence's onset (the reading before the last one at which that side's probability was at most ½);
    when fewer than half of them jumped since the last event (the change went into the disturbance),
    it runs from that onset to the detection; with the gate it starts no later than the gate's CUSUM
    side last stood at 0 (the jumps come after the gate opened, later than the change).  For
    ``settle_readings`` readings after an event the reference follows the posterior median of t and
    nothing is reported: the filter settles on the new rate (an overshoot's correction included)
    before the next change is looked for.

Events are kept as rows of :data:`EVENT_FIELDS` (the method's state array ``shift_events``), the
detector's scalars in ``shift`` and the last readings' cycles in ``shift_history``: a snapshot restores
them, so a restored session detects exactly what the uninterrupted one does.  O(N) per reading, no loop over particles.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from app.estimation.arrays import Array
from app.estimation.estimator_config import ShiftConfig
from app.estimation.filter import ParticleCloud
from app.estimation.stats import weighted_quantiles

#: Columns of an event row.
EVENT_FIELDS = ("cycles", "change_after_cycles", "change_before_cycles", "log_ratio", "log_ratio_low",
                "log_ratio_high", "direction")
#: Detector scalars, in the order of the ``shift`` state array: the CUSUM's sides, the cycles each last
#: stood at 0 and its lags; the last reading's cycles and the one before; the jump mode's reference,
#: its runs of readings past the probability per side, the readings left to settle, per side the
#: reading before the last one at which its probability was at most ½, and the last event's cycles.
_STATE_FIELDS = ("up", "down", "up_start", "down_start", "prev_cycles", "reference", "up_lag", "down_lag",
                 "before_prev", "up_run", "down_run", "settle", "up_onset", "down_onset", "event_cycles")
_PREV, _REF, _BEFORE_PREV, _RUN, _SETTLE, _ONSET, _EVENT = 4, 5, 8, 9, 11, 12, 14
#: Readings whose cycles the jump mode keeps, to widen an event's change interval to the next reading.
_HISTORY = 32
#: z of the two-sided 90 % interval of an event's size.
_Z90 = 1.6448536269514722
#: A size estimate 1 + β̂ is kept at least this (a rate cannot fall to 0).
_MIN_RATIO = 0.05
#: Largest |ln ratio| a detection proposes.
_MAX_LOG_RATIO = 3.0


class ShiftTracker:
    """The shift level of a cloud and its detector (module docstring)."""

    def __init__(self, cloud: ParticleCloud, cfg: ShiftConfig) -> None:
        self.cloud = cloud
        self.cfg = cfg
        cloud.extras["shift"] = np.zeros(cloud.n)
        if cfg.mode == "jump":  # the reading before the gap of each particle's last jump, and that gap's end
            cloud.extras["shift_after"] = np.zeros(cloud.n)
            cloud.extras["shift_before"] = np.zeros(cloud.n)
        # CUSUM sides, the cycles of the reading each side last stood at 0, the last reading's cycles,
        # the reference level of the jump mode
        self.state = np.zeros(len(_STATE_FIELDS))
        #: per side, the sums (Σ e g/S², Σ g²/S²) since that side last stood at 0
        self.sums = np.zeros((2, 2))
        self.events = np.empty((0, len(EVENT_FIELDS)))
        #: the cycles of the last readings, oldest first (0 before there were that many)
        self.history = np.zeros(_HISTORY)
        self._prev_mean = 0.0
        #: whether the level can be nonzero: from the start in the jump mode without a gate, after a
        #: detection (``cusum``) or the gate's first opening otherwise
        self._active = cfg.mode == "jump" and cfg.jump_gate is None
        #: the jump mode's gate: 1 while the innovations' CUSUM says the rate may have changed
        self.gate = 0.0

    # --------------------------------------------------------------- the transition
    def _gate_open(self) -> bool:
        return self.cfg.jump_gate is None or self.gate > 0

    def active(self) -> bool:
        """Whether any particle carries a nonzero level (before that the filter is the plain one)."""
        return self._active

    def before_predict(self, gap: float) -> None:
        """Before the transition over ``gap`` cycles: remember the mean crack; the jump mode draws its jumps."""
        c = self.cloud
        self._prev_mean = float(c.weights() @ c.a)
        if self.cfg.mode == "jump" and gap > 0 and self._gate_open():
            self._active = True
            jump = c.rng.random(c.n) < self.cfg.jump_probability
            size = c.rng.standard_normal(c.n)
            size *= self.cfg.jump_sd
            c.extras["shift"] = np.where(jump, c.extras["shift"] + size, c.extras["shift"])
            # the reading before this gap's start (the gap's start itself at the first reading)
            after = self.state[_BEFORE_PREV] if self.state[_PREV] == c.cycles else c.cycles
            c.extras["shift_after"] = np.where(jump, after, c.extras["shift_after"])
            c.extras["shift_before"] = np.where(jump, c.cycles + gap, c.extras["shift_before"])

    def log_load(self, log_load: Array | None) -> Array | None:
        """ln φ_i of the declared loads with the shift level added (None when neither applies)."""
        if not self._active:
            return log_load
        level = self.cloud.extras["shift"]
        return level if log_load is None else log_load + level

    # ------------------------------------------------------------------- detection
    def after_update(self, cycles: float, y: float, sigma: float, robust: bool, w_post: Array,
                     u: Array | float = 0.0) -> None:
        """After the measurement update (before resampling): run the detector, widen on a detection.

        ``u``: the disturbance of this step's transition (per particle or shared), which the jump
        mode's statistic adds to the level."""
        c = self.cloud
        self.state = self.state.copy()
        previous = float(self.state[_PREV])
        self.state[_BEFORE_PREV], self.state[_PREV] = previous, cycles
        self.history = np.append(self.history[1:], cycles)
        if c.predicted is None:
            return
        if self.cfg.mode == "jump":
            if self.cfg.jump_gate is not None:
                self._cusum(cycles, y, sigma, robust, self.cfg.gate_log_ratio)
                if max(self.state[0], self.state[1]) > self.cfg.jump_gate:
                    self.gate = 1.0
                elif self.state[0] <= 0.0 and self.state[1] <= 0.0:
                    self.gate = 0.0
            self._jump_detect(cycles, previous, w_post, u)
            return
        if not self._cusum(cycles, y, sigma, robust, self.cfg.detect_log_ratio):
            return
        fired = [side for side in (0, 1) if self.state[side] > self.cfg.threshold]
        if not fired:
            return
        side = max(fired, key=lambda s: self.state[s])
        seg = self.sums[side]
        beta = seg[0] / seg[1]
        se = 1.0 / math.sqrt(seg[1])
        log_ratio = self._log_ratio(beta)
        low, high = self._log_ratio(beta - _Z90 * se), self._log_ratio(beta + _Z90 * se)
        start = float(self.state[2 + side])
        self._record(cycles, start, self._next_reading(start), log_ratio, low, high, 1.0 if side == 0 else -1.0)
        self._widen(log_ratio)
        self.state[0:2] = 0.0
        self.state[2:4] = cycles
        self.state[6:8] = 0.0
        self.sums = np.zeros((2, 2))

    def _cusum(self, cycles: float, y: float, sigma: float, robust: bool, delta: float) -> bool:
        """One reading of the two-sided CUSUM against a log-rate change of ±``delta`` (module docstring);
        False when the reading says nothing of the rate."""
        c = self.cloud
        # an outlier applied with the heavy-tailed likelihood says nothing reliable of the rate
        if robust or c.predicted is None:
            return False
        mean, sd_a = c.predicted
        growth = mean - self._prev_mean
        s2 = sd_a * sd_a + sigma * sigma
        if not (growth > 0 and s2 > 0):
            return False
        e = y - mean
        gain = sd_a * sd_a / s2
        sums = self.sums.copy()
        for side, sign in ((0, 1.0), (1, -1.0)):
            # the change's signature since this side's start: this gap's growth plus the lag the
            # update left at the previous reading (the cloud follows a reading by the gain only)
            h = growth + self.state[6 + side]
            shift = h * (math.exp(sign * delta) - 1.0)
            llr = (e * shift - 0.5 * shift * shift) / s2
            value = self.state[side] + llr
            if value <= 0.0:
                self.state[side], self.state[2 + side], self.state[6 + side] = 0.0, cycles, 0.0
                sums[side] = 0.0
            else:
                self.state[side] = value
                self.state[6 + side] = (1.0 - gain) * h
                sums[side] += (e * h / s2, h * h / s2)
        self.sums = sums
        return True

    @staticmethod
    def _log_ratio(beta: float) -> float:
        return float(np.clip(math.log(max(1.0 + beta, _MIN_RATIO)), -_MAX_LOG_RATIO, _MAX_LOG_RATIO))

    def _next_reading(self, start: float) -> float:
        """Cycles of the first reading after ``start`` in the window, else ``start`` (unknown)."""
        later = self.cloud.window[:, 0][self.cloud.window[:, 0] > start]
        return float(later[0]) if later.size else start

    def _widen(self, log_ratio: float) -> None:
        c = self.cloud
        pick = c.rng.random(c.n) < self.cfg.jump_fraction
        z = c.rng.standard_normal(c.n)
        z *= self.cfg.jump_sd
        z += log_ratio
        c.extras["shift"] = np.where(pick, c.extras["shift"] + z, c.extras["shift"])
        self._active = True

    def _jump_detect(self, cycles: float, previous: float, w: Array, u: Array | float) -> None:
        """The jump mode's event rule (module docstring); reads the cloud, moves nothing."""
        c, cfg, s = self.cloud, self.cfg, self.state
        offset = np.add(c.extras["shift"], u)
        if s[_SETTLE] > 0:  # settling after an event: the reference follows the posterior
            s[_REF] = float(weighted_quantiles(offset, w, (0.5,))[0])
            s[_SETTLE] -= 1
            s[_RUN:_RUN + 2] = 0.0
            s[_ONSET:_ONSET + 2] = previous
            return
        d = offset - s[_REF]
        delta = cfg.detect_log_ratio
        prob = (float(w @ (d > delta)), float(w @ (d < -delta)))
        for side in (0, 1):
            if prob[side] > cfg.detect_probability:
                s[_RUN + side] += 1
            else:
                s[_RUN + side] = 0.0
                if prob[side] <= 0.5:
                    s[_ONSET + side] = previous
        fired = [side for side in (0, 1) if s[_RUN + side] >= cfg.detect_readings]
        if not fired:
            return
        side = max(fired, key=lambda k: prob[k])
        sign = 1.0 if side == 0 else -1.0
        moved = sign * d > delta  # the particles that carry the change, and its posterior given it happened
        wm = w[moved]
        low, mid, high = weighted_quantiles(d[moved], wm, (0.05, 0.5, 0.95))
        # when: the gaps the carriers jumped in since the last event widened by one reading either side, and
        # not after the evidence began; from then on when the change went into the disturbance instead
        onset = float(s[_ONSET + side])
        jumped = c.extras["shift_before"][moved] > s[_EVENT]
        if float(wm @ jumped) >= 0.5 * float(wm.sum()):
            start = float(weighted_quantiles(c.extras["shift_after"][moved][jumped], wm[jumped], (0.05,))[0])
            end = float(weighted_quantiles(c.extras["shift_before"][moved][jumped], wm[jumped], (0.95,))[0])
            later = self.history[self.history > end]
            start, end = min(start, onset), float(later[0]) if later.size else cycles
        else:
            start, end = onset, cycles
        if cfg.jump_gate is not None:  # the gate's CUSUM places the change no later than its side last stood at 0
            start = min(start, float(s[2 + side]))
        self._record(cycles, start, max(end, start), float(mid), float(low), float(high), sign)
        s[_REF] += float(mid)
        s[_RUN:_RUN + 2] = 0.0
        s[_SETTLE] = float(cfg.settle_readings)
        s[_EVENT] = cycles

    def _record(self, cycles: float, after: float, before: float, log_ratio: float, low: float, high: float,
                direction: float) -> None:
        row = np.array([[cycles, after, before, log_ratio, low, high, direction]])
        self.events = np.concatenate((self.events, row))

    def new_life(self) -> None:
        """A renewal (SPEC §8.2): the level and the detector start again from the new life's readings,
        as the WOA window does; a level learnt on the old crack's path is not carried into the new one
        (docs/estimation.md "Undeclared shifts").  The events found so far stay."""
        c = self.cloud
        for key in ("shift", "shift_after", "shift_before"):
            if key in c.extras:
                c.extras[key] = np.zeros_like(c.extras[key])
        self.state = np.zeros(len(_STATE_FIELDS))
        self.sums = np.zeros((2, 2))
        self.history = np.zeros(_HISTORY)
        self.gate = 0.0
        self._prev_mean = 0.0
        self._active = self.cfg.mode == "jump" and self.cfg.jump_gate is None

    # -------------------------------------------------------------------- reading
    def level_summary(self, w: Array) -> dict[str, float]:
        """The level's posterior now: weighted mean, 5 % and 95 % of ℓ (log rate); the jump mode's
        reference (the offset its events are measured from) too."""
        level = self.cloud.extras["shift"]
        low, high = weighted_quantiles(level, w, (0.05, 0.95))
        out = {"log_ratio": float(w @ level), "log_ratio_low": float(low), "log_ratio_high": float(high)}
        if self.cfg.mode == "jump":
            out["reference_log_ratio"] = float(self.state[_REF])
        return out

    @staticmethod
    def event_dict(row: Array) -> dict[str, Any]:
        """An event row as the record a service would store (``rate_shift``)."""
        values = dict(zip(EVENT_FIELDS, (float(v) for v in row), strict=True))
        return {
            "kind": "rate_shift",
            "cycles": values["cycles"],
            "change_between_cycles": [values["change_after_cycles"], values["change_before_cycles"]],
            "ratio": math.exp(values["log_ratio"]),
            "ratio_interval": [math.exp(values["log_ratio_low"]), math.exp(values["log_ratio_high"])],
            "direction": "up" if values["direction"] > 0 else "down",
        }

    def event_dicts(self) -> list[dict[str, Any]]:
        return [self.event_dict(row) for row in self.events]

    # ---------------------------------------------------------------- snapshots
    def state_arrays(self) -> dict[str, Array]:
        return {"shift": np.concatenate((self.state, self.sums.ravel(), [float(self._active), self.gate])),
                "shift_events": self.events.ravel(), "shift_history": self.history}

    def load_state_arrays(self, arrays: dict[str, Array]) -> None:
        values = np.asarray(arrays["shift"], dtype=float)
        k = len(_STATE_FIELDS)
        if values.shape not in ((k + 5,), (k + 6,)):  # k + 5: stored before the gate (always open)
            raise ValueError("shift detector state has the wrong shape (a snapshot of another engine version?)")
        self.state = values[:k].copy()
        self.sums = values[k:k + 4].reshape(2, 2).copy()
        self._active = bool(values[k + 4])
        self.gate = float(values[k + 5]) if values.shape[0] > k + 5 else 0.0
        self.events = np.asarray(arrays["shift_events"], dtype=float).reshape(-1, len(EVENT_FIELDS)).copy()
        history = np.asarray(arrays["shift_history"], dtype=float)
        if history.shape != (_HISTORY,):
            raise ValueError("shift detector history has the wrong shape")
        self.history = history.copy()
