"""Neural-network extended Kalman filter (paper §6, eqs. 3-5; docs/algorithms.md E; Kramer & Stubberud).

The state of :class:`TargetTrackingEkf` (robot pose in odom; the tracked target's position and
velocity relative to the robot, in base_link; see core.ekf) is joined by the weights ``w`` of a
small MLP: ``x = [x_robot (3); x_target (4); w (n_w)]``.

Prediction (eq. 3): ``x_u = f_true(x_u, u) + NN(x_net; w)``, ``w_k+1 = w_k + noise (Q_w)``.
f_true is core.ekf's omni forward kinematics with the constant-velocity target. The network's
output is mapped into the state as physical corrections (choice):

- robot: a correction ``dw_j`` of each wheel's speed as the floor sees it, so that the body
  twist is ``T (w_enc + dw)`` (T the omni forward kinematics). The increment of eq. 3 is
  ``f_true(x, T (w_enc + dw)) - f_true(x, T w_enc)``: pose *and* relative target move exactly as
  the kinematics move them. A wrong wheel radius (``dw = 0.1 w``) and slip
  (``dw = -s(w) w``) are one smooth odd function of one wheel's speed;
- target: an acceleration ``a`` in base_link (``dv = a dt``, ``dq = a dt^2 / 2``): what the CV
  model lacks on a manoeuvre (on a circle ``a = Omega x v``, a function of the target velocity).

Network input (eq. 4, choice): the control (each encoder wheel speed) and the target's velocity
in base_link, normalised by fixed scales. The pose is left out on purpose: a correction that
depended on where the robot happens to be in its odom frame, or on its odom heading, would not
generalise (the mismatches of interest do not depend on them). See :class:`CorrectionMlp` for the
network's shape and why.

Update (eq. 5): the EKF update of core.ekf (range and bearing, residual wrapped), through
filterpy; the measurement does not depend on the weights, so they are corrected through their
cross-covariance with the relative target built up by the prediction Jacobian ``d NN / d w``
(and ``d NN / d x``), in closed form (:meth:`CorrectionMlp.evaluate_analytic`, the default; torch
autograd with ``NekfConfig.jacobian = "autograd"``, one backward pass for all output rows: the
first version, 0.72 ms against 0.09 ms per evaluation, docs/algorithms.md E). The weights are
thus trained by the filter itself, online (docs/algorithms.md E's main form); the pose follows
through its cross-covariance with the weights.

Priors and Q_w: evidence-gated learning (choice, measured with bench/bench_nekf.py). The
weights start with the output layer at zero (the NEKF starts as the EKF). Without a mismatch
every bit of learnt noise integrates into the dead-reckoned pose, which nothing observes; with a
fixed prior that is a trade-off (the previous version, fixed Q_w 1e-8 of the prior variance per
second, 4 seeds x 60 s: wheel prior 0.03 gave pose 0.95x the EKF without mismatch but only 0.81x
under the wheel-radius error; 0.15 gave 0.126x under the error but 1.95x without). So the prior
is small (per output weight; hidden layer a tenth of that, so the model is
nearly linear in the weights that learn and the EKF's linearisation of ``W2 tanh(W1 x)`` nearly
exact; defaults 0.06 wheel, 0.1 target) and the weights' process noise is opened by evidence: per
block, the Wald statistic of the learnt function at fixed reference inputs against the filter's own weight covariance
(:meth:`NeuralEkf.block_significance`: "is the correction learnt so far distinguishable from
zero?"); above ``evidence_threshold`` the block's Q_w grows linearly to ``evidence_noise`` (per
second, times its prior variance) at twice the threshold. With a consistent model the posterior
mean of the weights stays within a fraction of its std of zero (statistic ~0.0-0.1 measured), so
Q_w stays at its floor and the weights' covariance only shrinks; a real mismatch pushes the
correction out of its uncertainty within seconds, and the inflated Q_w then lets the weights
follow it quickly (positive feedback that ends when the residual is white: the gain, not the
gate, decides where the weights go). The gate is a function of the state and covariance only,
not of the case; the Jacobians of the filter are untouched (all weights are states, updated by
the gain, with autograd Jacobians).

Measured on the way (ratios NEKF/EKF, headline RMSE of bench_nekf): a gate on the innovations
instead (running mean of the whitened innovation over 2 s against its chi-square level) hardly
sees the wheel-radius error (the target-velocity state absorbs most of it) but fires on the
manoeuvre, so it was dropped. Wald gate, 2 seeds: prior 0.03, threshold 4: none 1.02, wheel 0.78
(the gate opens too late). 4 seeds: prior 0.05/0.05, threshold 0.5, evidence_noise 10: none
1.04, wheel 0.47, slip 0.55, manoeuvre 0.28, but a threshold below the statistic's no-mismatch
expectation opens the gate by chance in test_nekf's low-noise consistency runs and makes the
filter conservative there (NEES in band on 64 % of ticks; < 80 % fails); thresholds 2 (wheel) and 4
(target): wheel 0.54 with prior 0.05, 0.46 with 0.06; target prior 0.1 instead of 0.05: NEES
in band on 83 % of ticks and the manoeuvre pose 2.4x instead of 4.5x. Defaults: priors 0.06
(wheel) and 0.1 (target), thresholds 2 and 4, evidence_noise 30, Q_w floor 1e-8.

Covariance: predicted as ``F P F^T + Q`` (filterpy), updated in filterpy's Joseph form, kept
symmetric; torch runs single-threaded in float64 with a seeded initialisation, so a run is a
pure function of its inputs.

``NekfConfig.freeze`` holds the network out of the filter (output added, but no learning:
zero weight covariance and noise); with the output layer at zero that is the plain EKF
exactly, which the tests use to check the augmented algebra.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from swarm_tracking.core.ekf import (
    STATE_DIM,
    TARGET_POSITION,
    TARGET_VELOCITY,
    EkfNoise,
    TargetTrackingEkf,
)
from swarm_tracking.core.geometry import wrap_angle
from swarm_tracking.core.observation.fits import solve_vector
from swarm_tracking.core.omni import OmniGeometry

N_OUTPUTS = 5  # wheel speed corrections (3), target acceleration (2)


@dataclass(frozen=True)
class NekfConfig:
    """The NEKF's own parameters (the EKF's are core.ekf.EkfNoise)."""

    hidden: int = 8  # tanh units of each block (wheel, target) of the one hidden layer
    weight_noise: float = 1e-8  # Q_w: random-walk variance per second of each weight, times its prior variance
    wheel_weight_std: float = 0.06  # prior std of each output weight of the wheel block (they start at 0)
    target_weight_std: float = 0.1  # prior std of each output weight of the target block (they start at 0)
    first_layer_std_scale: float = 0.1  # prior std of the hidden layer's weights, relative to their block's
    seed: int = 0  # torch generator of the initial hidden-layer weights
    wheel_speed_scale: float = 10.0  # rad/s: input normalisation
    target_velocity_scale: float = 0.5  # m/s: input normalisation
    wheel_correction_scale: float = 2.0  # rad/s of wheel speed per unit network output
    acceleration_scale: float = 0.2  # m/s^2 per unit network output
    freeze: bool = False  # no learning: the network's weights get no covariance and no noise
    # evidence-gated Q_w (module docstring): extra random-walk variance per second (times the prior
    # variance) per unit evidence
    evidence_noise: float = 30.0
    evidence_threshold: float = 2.0  # Wald statistic of the wheel block below which its gated Q_w is off
    target_evidence_threshold: float = 4.0  # the same for the target block
    # wheel block: one network per wheel (True) or one shared by the three wheels (False, the first design)
    per_wheel: bool = False
    # the network's Jacobians: "analytic" (CorrectionMlp.evaluate_analytic, numpy) or "autograd" (torch)
    jacobian: str = "analytic"
    # target block: one per target identity (True: each class id keeps its own learnt motion model,
    # stored while another target is followed) or one shared by every target followed (False, the first design)
    per_target: bool = False


class CorrectionMlp:
    """The MLP as a function of a flat weight vector, with its autograd Jacobians.

    One hidden layer of ``2 * hidden`` tanh units, no biases, in two blocks (choice):

    - wheel block: ``dw_j = W2 . tanh(W1 * w_j)``, one input and one output, the *same*
      weights for the three wheels (the wheels are alike; one function learnt from three
      wheels' data, and a twist correction that the kinematics couple, instead of three free
      twist components of which yaw is barely observable from one target). With
      ``wheel_nets = 3`` (``NekfConfig.per_wheel``) each wheel has its own ``W1_j, W2_j``:
      the swarm world's mismatch (core.world) is a different scale per wheel (its own radius
      and encoder scale), which one shared odd function cannot fit (the common part only);
    - target block: ``a = W2t tanh(W1t v)``, the target velocity in, the acceleration out.

    No biases: the network is odd and ``NN(0) = 0``. A constant output (a velocity drift of the
    robot, a constant acceleration of the target) is not observable from relative range and
    bearing to a target of unknown velocity, so a bias would be an unobservable state that
    wanders; and wheels that stand still move nothing, whatever the mismatch. Two blocks:
    robot drift and target acceleration trade off against each other in the relative
    measurement; letting one depend on the other's inputs would let each absorb the other's
    errors.

    Layout of ``w``: W1 (hidden), W2 (hidden) of the wheel block (per wheel, wheel 0 first, when
    ``wheel_nets`` is 3), W1t (hidden x 2), W2t (2 x hidden), row-major. :meth:`evaluate`
    returns the five outputs and, from torch autograd, ``d out / d w`` and ``d out / d v``: the
    network is evaluated once per output row on a replicated weight tensor and one backward pass
    of ``sum_i out_i[i]`` yields every row's gradient (~3x faster than torch.func.jacrev here);
    :meth:`evaluate_analytic` gives the same in closed form (the default, ~8x faster again).
    """

    def __init__(self, hidden: int, wheel_nets: int = 1):
        if wheel_nets not in (1, 3):
            raise ValueError(f"wheel_nets must be 1 (shared) or 3 (one per wheel), got {wheel_nets}")
        self.hidden = h = int(hidden)
        self.wheel_nets = n = int(wheel_nets)
        o = 2 * h * n  # the target block's offset
        self.target_offset = o
        self.wheel_block = slice(0, o)
        self.target_block = slice(o, o + 4 * h)
        wheel_first = np.concatenate([np.arange(2 * h * j, 2 * h * j + h) for j in range(n)])
        wheel_output = wheel_first + h
        self.first_layer = np.r_[wheel_first, np.arange(o, o + 2 * h)]
        self.output_layer = np.r_[wheel_output, np.arange(o + 2 * h, o + 4 * h)]
        self.size = o + 4 * h
        # wheel j's sub-block: its own (wheel_nets 3) or the shared one
        self._net_of_wheel = np.arange(3) if n == 3 else np.zeros(3, dtype=int)
        self._eye = torch.eye(N_OUTPUTS, dtype=torch.float64)

    def initial_weights(self, seed: int) -> np.ndarray:
        """Hidden layer: Xavier-uniform per block from a seeded generator; output layer: 0."""
        h, o = self.hidden, self.target_offset
        generator = torch.Generator().manual_seed(int(seed))
        w = torch.zeros(self.size, dtype=torch.float64)
        for j in range(self.wheel_nets):
            w[2 * h * j : 2 * h * j + h] = (torch.rand(h, generator=generator, dtype=torch.float64) * 2.0 - 1.0) * (
                np.sqrt(6.0 / (1 + h))
            )
        w[o : o + 2 * h] = (torch.rand(2 * h, generator=generator, dtype=torch.float64) * 2.0 - 1.0) * np.sqrt(
            6.0 / (2 + h)
        )
        return w.numpy().copy()

    def prior_std(self, wheel: float, target: float, first_layer: float) -> np.ndarray:
        """Per-weight prior std (Q_w is scaled alike)."""
        std = np.full(self.size, float(wheel))
        std[self.target_block] = float(target)
        std[self.first_layer] *= first_layer
        return std

    def _wheel_layers(self, w):
        """(W1, W2) of each wheel, (..., 3, h) (a view of the shared block when wheel_nets is 1)."""
        h = self.hidden
        blocks = w[..., : self.target_offset].reshape(*w.shape[:-1], self.wheel_nets, 2 * h)
        blocks = blocks[..., self._net_of_wheel, :]
        return blocks[..., :h], blocks[..., h:]

    def forward(self, w: torch.Tensor, wheels: torch.Tensor, velocity: torch.Tensor) -> torch.Tensor:
        """Batched: w (B, n_w), wheels (B, 3), velocity (B, 2) -> (B, 5) (normalised units)."""
        h, o = self.hidden, self.target_offset
        w1, w2 = self._wheel_layers(w)  # (B, 3, h)
        wheel_out = (torch.tanh(wheels.unsqueeze(2) * w1) * w2).sum(2)  # (B, 3)
        w1t = w[:, o : o + 2 * h].reshape(-1, h, 2)
        w2t = w[:, o + 2 * h : o + 4 * h].reshape(-1, 2, h)
        target_out = torch.bmm(w2t, torch.tanh(torch.bmm(w1t, velocity.unsqueeze(2)))).squeeze(2)  # (B, 2)
        return torch.cat([wheel_out, target_out], dim=1)

    def output(self, w: np.ndarray, wheels: np.ndarray, velocity: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            out = self.forward(
                torch.as_tensor(np.asarray(w, float)).unsqueeze(0),
                torch.as_tensor(np.asarray(wheels, float)).unsqueeze(0),
                torch.as_tensor(np.asarray(velocity, float)).unsqueeze(0),
            )
        return out[0].numpy().copy()

    def evaluate(self, w: np.ndarray, wheels: np.ndarray, velocity: np.ndarray):
        """(out (5,), d out / d w (5, n_w), d out / d velocity (5, 2)) by torch autograd."""
        w_rep = torch.as_tensor(np.asarray(w, float)).expand(N_OUTPUTS, self.size).clone().requires_grad_(True)
        v_rep = torch.as_tensor(np.asarray(velocity, float)).expand(N_OUTPUTS, 2).clone().requires_grad_(True)
        wheels_rep = torch.as_tensor(np.asarray(wheels, float)).expand(N_OUTPUTS, 3)
        out = self.forward(w_rep, wheels_rep, v_rep)
        (out * self._eye).sum().backward()
        w_grad, v_grad = w_rep.grad, v_rep.grad
        assert w_grad is not None and v_grad is not None  # both require grad and reach the output
        return out[0].detach().numpy().copy(), w_grad.numpy().copy(), v_grad.numpy().copy()

    def wheel_output(self, w: np.ndarray, wheels: np.ndarray) -> np.ndarray:
        """The wheel block's three outputs, computed as :meth:`evaluate_analytic` computes them."""
        w1, w2 = self._wheel_layers(np.asarray(w, float))  # (3, h)
        return (np.tanh(np.asarray(wheels, float)[:, None] * w1) * w2).sum(1)

    def evaluate_analytic(self, w: np.ndarray, wheels: np.ndarray, velocity: np.ndarray):
        """:meth:`evaluate` in closed form with numpy (the same network, the same three results).

        Wheel block ``out_j = sum_i W2_i tanh(W1_i u_j)``: ``d out_j / d W1_i = W2_i (1 - t_ji^2) u_j``,
        ``d out_j / d W2_i = t_ji``. Target block ``a = W2t tanh(W1t v)``: ``d a_r / d W1t_ik =
        W2t_ri (1 - tt_i^2) v_k``, ``d a_r / d W2t_r'i = [r = r'] tt_i``, ``d a / d v = W2t diag(1 -
        tt^2) W1t``. Why (issue 9): torch's per-call overhead (tensor creation, autograd graph,
        backward) was most of a NEKF step for a network this small; test_nekf checks this against
        autograd and finite differences. Agrees with autograd to float64 rounding, not bit for bit.
        """
        h, o = self.hidden, self.target_offset
        w = np.asarray(w, float)
        u = np.asarray(wheels, float)
        v = np.asarray(velocity, float)
        out = np.zeros(N_OUTPUTS)
        d_w = np.zeros((N_OUTPUTS, self.size))
        d_v = np.zeros((N_OUTPUTS, 2))
        w1, w2 = self._wheel_layers(w)  # (3, h)
        t = np.tanh(u[:, None] * w1)  # (3, h)
        out[0:3] = (t * w2).sum(1)
        d_first = w2 * (1.0 - t * t) * u[:, None]
        if self.wheel_nets == 1:
            d_w[0:3, 0:h] = d_first
            d_w[0:3, h : 2 * h] = t
        else:
            for j in range(3):
                d_w[j, 2 * h * j : 2 * h * j + h] = d_first[j]
                d_w[j, 2 * h * j + h : 2 * h * (j + 1)] = t[j]
        w1t, w2t = w[o : o + 2 * h].reshape(h, 2), w[o + 2 * h : o + 4 * h].reshape(2, h)
        tt = np.tanh(w1t @ v)  # (h,)
        out[3:5] = w2t @ tt
        slope = w2t * (1.0 - tt * tt)  # (2, h): d a_r / d (W1t v)_i
        d_w[3:5, o : o + 2 * h] = (slope[:, :, None] * v[None, None, :]).reshape(2, 2 * h)
        d_w[3, o + 2 * h : o + 3 * h] = tt
        d_w[4, o + 3 * h : o + 4 * h] = tt
        d_v[3:5] = slope @ w1t
        return out, d_w, d_v


REFERENCE_WHEEL = np.array([0.3, 0.6, 1.0])  # normalised wheel speeds (3, 6, 10 rad/s) at which the gate looks
REFERENCE_VELOCITY = np.array([0.6, 0.6])  # normalised target velocity (0.3, 0.3 m/s) at which the gate looks


def _wald(o: np.ndarray, J: np.ndarray, P: np.ndarray) -> float:
    S = J @ P @ J.T
    S = S + np.eye(len(S)) * (1e-12 + 1e-9 * np.trace(S))
    return float(o @ solve_vector(S, o))  # np.linalg.solve, bit for bit


class NeuralEkf(TargetTrackingEkf):
    """EKF of core.ekf with the MLP's weights as extra states (paper §6, eqs. 3-5)."""

    def __init__(
        self,
        geometry: OmniGeometry | None = None,
        noise: EkfNoise | None = None,
        config: NekfConfig | None = None,
        **ekf_kwargs,
    ):
        torch.set_num_threads(1)  # 2 cores shared by many processes; also keeps runs reproducible
        self.config = config if config is not None else NekfConfig()
        if self.config.jacobian not in ("analytic", "autograd"):
            raise ValueError(f"NekfConfig.jacobian must be 'analytic' or 'autograd', got {self.config.jacobian!r}")
        self.net = CorrectionMlp(self.config.hidden, 3 if self.config.per_wheel else 1)
        self.extra_states = self.net.size
        self.weights_slice = slice(STATE_DIM, STATE_DIM + self.net.size)
        c = self.config
        self._initial_weights = self.net.initial_weights(c.seed)
        self._block_of_weight = np.zeros(self.net.size, dtype=int)
        self._block_of_weight[self.net.target_block] = 1
        self._weight_std = self.net.prior_std(c.wheel_weight_std, c.target_weight_std, c.first_layer_std_scale)
        super().__init__(geometry, noise, **ekf_kwargs)
        self.last_correction = np.zeros(N_OUTPUTS)

    # -- state ----------------------------------------------------------------------------------

    def reset_extra_states(self) -> None:
        self.evidence_blocks = np.zeros(2)
        self._kf.x[self.weights_slice] = self._initial_weights
        std = 0.0 if self.config.freeze else self._weight_std
        self._kf.P[self.weights_slice, self.weights_slice] = np.diag(np.square(std) * np.ones(self.net.size))
        #: per_target: the target block (weights, covariance) of each target identity not followed now
        self.target_models: dict = {}

    def _initialise_target(self, z: np.ndarray, R: np.ndarray, target_id, cause: str = "first") -> None:
        """core.ekf's re-initialisation (cause: core.ekf.REINIT_CAUSES); with ``per_target`` a different
        target identity also swaps the target block of the network: the outgoing target's learnt motion
        model (weights and their covariance) is stored under its id, the incoming one's restored (a target not seen
        before starts from the prior). The swapped block is uncorrelated with the rest of the state
        (a model of another target says nothing about this one, nor about the robot)."""
        outgoing = self.target_id
        if self.config.per_target and target_id != outgoing and not self.config.freeze:
            x, P = self._kf.x, self._kf.P
            block = np.arange(STATE_DIM + self.net.target_block.start, STATE_DIM + self.net.target_block.stop)
            if outgoing is not None:
                self.target_models[outgoing] = (x[block].copy(), P[np.ix_(block, block)].copy())
            stored = self.target_models.pop(target_id, None)
            if stored is None:
                weights = self._initial_weights[self.net.target_block]
                covariance = np.diag(np.square(self._weight_std[self.net.target_block]))
            else:
                weights, covariance = stored
            x[block] = weights
            P[block, :] = 0.0
            P[:, block] = 0.0
            P[np.ix_(block, block)] = covariance
        super()._initialise_target(z, R, target_id, cause)

    @property
    def weights(self) -> np.ndarray:
        return self._kf.x[self.weights_slice].copy()

    def wheel_speed_correction(self, wheel_speeds) -> np.ndarray:
        """The learnt ``dw`` (rad/s) for these encoder wheel speeds (no target involved)."""
        u = np.asarray(wheel_speeds, float) / self.config.wheel_speed_scale
        if self.config.jacobian == "analytic":  # the wheel outputs alone: no Jacobians (issue 9)
            out = self.net.wheel_output(self._kf.x[self.weights_slice], u)
        else:
            out = self.net.output(self.weights, u, np.zeros(2))[:3]
        return out * self.config.wheel_correction_scale

    def corrected_twist(self, wheel_speeds) -> np.ndarray:
        """Body twist (vx, vy, wz) with the learnt wheel correction (what odom publishes)."""
        u = np.asarray(wheel_speeds, float)
        return self._twist_per_wheel_speed @ (u + self.wheel_speed_correction(u))

    # -- eq. 3 ----------------------------------------------------------------------------------

    def prediction_correction(self, x: np.ndarray, wheel_speeds: np.ndarray, dt: float):
        """``x_uNet`` of eq. 3 as a state increment over ``dt``, with its Jacobian (n x n).

        Robot block: ``delta = f_true(x, T (u + dw)) - f_true(x, T u)`` (pose and relative target,
        exactly); target block: the acceleration ``a`` adds ``a dt^2 / 2`` and ``a dt``. The
        Jacobian is ``F(T (u + dw)) - F(T u)`` plus, through ``d f / d twist`` and the map of
        ``a``, the network's autograd Jacobians with respect to its inputs (the target
        velocity) and its weights.
        """
        c = self.config
        n = len(x)
        twist = self._twist_per_wheel_speed @ wheel_speeds
        velocity = x[TARGET_VELOCITY] if self.has_target else np.zeros(2)
        evaluate = self.net.evaluate_analytic if c.jacobian == "analytic" else self.net.evaluate
        out, d_out_d_w, d_out_d_v = evaluate(
            x[self.weights_slice], wheel_speeds / c.wheel_speed_scale, velocity / c.target_velocity_scale
        )
        if not self.has_target:  # no target state to correct (its covariance is a placeholder)
            out[3:], d_out_d_w[3:], d_out_d_v[3:] = 0.0, 0.0, 0.0
        self.last_correction = out.copy()
        twist_per_output = self._twist_per_wheel_speed * c.wheel_correction_scale
        # the plain term is predict's own f_true (computed once: self.plain_motion); F's appended
        # block cancels in the difference, so both are kept to their first seven rows and columns
        x_plain, F_plain = self.plain_motion(x, twist, dt)
        x_corrected, F_corrected, G_corrected = self._twist_motion(x, twist + twist_per_output @ out[:3], dt)
        a = c.acceleration_scale
        M = np.zeros((n, N_OUTPUTS))  # d delta / d out
        M[:, 0:3] = G_corrected @ twist_per_output
        M[TARGET_POSITION, 3:5] = np.eye(2) * (0.5 * a * dt * dt)
        M[TARGET_VELOCITY, 3:5] = np.eye(2) * (a * dt)

        delta = x_corrected - x_plain
        delta[2] = wrap_angle(delta[2])
        delta[TARGET_POSITION] += M[TARGET_POSITION, 3:5] @ out[3:5]
        delta[TARGET_VELOCITY] += M[TARGET_VELOCITY, 3:5] @ out[3:5]

        jacobian = np.zeros((n, n))
        jacobian[: len(F_plain), : len(F_plain)] = F_corrected - F_plain  # zero elsewhere: 1 - 1 and 0 - 0
        if self.has_target:
            jacobian[:, TARGET_VELOCITY] += M @ d_out_d_v / c.target_velocity_scale
        if not c.freeze:
            jacobian[:, self.weights_slice] = M @ d_out_d_w
        return delta, jacobian

    def process_noise(self, G: np.ndarray, dt: float) -> np.ndarray:
        Q = super().process_noise(G, dt)
        if not self.config.freeze:
            self._update_evidence()
            rate = self.config.weight_noise + self.config.evidence_noise * self.evidence_blocks[self._block_of_weight]
            Q[self.weights_slice, self.weights_slice] += np.diag(np.square(self._weight_std) * (rate * dt))
        return Q

    # -- evidence ------------------------------------------------------------------------------

    def block_significance(self) -> np.ndarray:
        """Per block (wheel, target): the Wald statistic ``o^T (J P_w J^T)^-1 o`` of the learnt
        function at fixed reference inputs (``o`` its outputs there, ``J`` their weight Jacobian,
        ``P_w`` the block's weight covariance): how far the correction is from zero in the
        filter's own standard deviations. Closed form (the block is ``W2 tanh(W1 x)``), numpy:
        this is bookkeeping of the gate, not part of the filter's linearisation."""
        h, o = self.net.hidden, self.net.target_offset
        x, P = self._kf.x[self.weights_slice], self._kf.P[self.weights_slice, self.weights_slice]
        stats = np.zeros(2)
        # wheel block at normalised wheel speeds REFERENCE_WHEEL: out_j = sum_i w2_i tanh(w1_i u_j),
        # each wheel network's outputs there (one shared, or one per wheel)
        n_ref = len(REFERENCE_WHEEL)
        outputs = np.empty(n_ref * self.net.wheel_nets)
        rows = np.zeros((n_ref * self.net.wheel_nets, o))
        for j in range(self.net.wheel_nets):
            w1, w2 = x[2 * h * j : 2 * h * j + h], x[2 * h * j + h : 2 * h * (j + 1)]
            t = np.tanh(np.outer(REFERENCE_WHEEL, w1))  # (3, h)
            row = rows[n_ref * j : n_ref * (j + 1)]
            row[:, 2 * h * j : 2 * h * j + h] = w2 * (1.0 - t * t) * REFERENCE_WHEEL[:, None]
            row[:, 2 * h * j + h : 2 * h * (j + 1)] = t
            outputs[n_ref * j : n_ref * (j + 1)] = t @ w2
        stats[0] = _wald(outputs, rows, P[self.net.wheel_block, self.net.wheel_block])
        # target block at normalised velocity REFERENCE_VELOCITY: a = W2t tanh(W1t v)
        w1t, w2t = x[o : o + 2 * h].reshape(h, 2), x[o + 2 * h : o + 4 * h].reshape(2, h)
        tt = np.tanh(w1t @ REFERENCE_VELOCITY)  # (h,)
        d_first = (w2t * (1.0 - tt * tt))[:, :, None] * REFERENCE_VELOCITY[
            None, None, :
        ]  # (2, h, 2): d a_r / d W1t[i, k]
        # [d_first | kron(I2, tt)], the Kronecker block written out (0 * tt, not 0: the same signed zeros)
        J = np.empty((2, 4 * h))
        J[:, : 2 * h] = d_first.reshape(2, 2 * h)
        J[0, 2 * h : 3 * h] = J[1, 3 * h :] = tt
        J[0, 3 * h :] = J[1, 2 * h : 3 * h] = 0.0 * tt
        stats[1] = _wald(w2t @ tt, J, P[self.net.target_block, self.net.target_block])
        return stats

    def _update_evidence(self) -> None:
        """Per-block gate in [0, 1] of the evidence-driven Q_w (module docstring), before each
        prediction: 0 while the learnt correction is within its uncertainty of zero."""
        c = self.config
        if c.evidence_noise <= 0.0 or c.freeze:
            return
        stats = self.block_significance()
        self.evidence_blocks = np.clip(
            stats / np.array([c.evidence_threshold, c.target_evidence_threshold]) - 1.0, 0.0, 1.0
        )
