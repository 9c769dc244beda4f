"""Batched continuous-time recurrent neural network (Beer 1995), one network per robot.

Neuron model (SPEC section 4, ours), forward Euler with dt = 1 control step::

    tau_i dgamma_i/dt = -gamma_i + sum_j W_ij A_j + sum_k V_ik I_k
    A_i = sigmoid(gamma_i + theta_i),   sigmoid(x) = 1 / (1 + exp(-x))

Order of one step t -> t+1 (time in control steps):

1. ``A(t)`` is the activity of the current state (computed at the end of the previous step,
   or at ``reset``), with clamped neurons replaced by their constants;
2. ``gamma(t+1) = gamma(t) + (1/tau) * (-gamma(t) + W A(t) + V I(t))``, evaluated as
   ``(1 - 1/tau) * gamma(t) + (1/tau) * (W A(t) + V I(t))`` (so tau = 1 gives exactly
   ``gamma(t+1) = W A(t) + V I(t)``);
3. ``A(t+1) = sigmoid(gamma(t+1) + theta)``, clamps applied again; ``step`` returns it, and
   it is what drives the motors at step t.  A neuron with tau = 1 therefore follows its input
   ``I(t)`` within the same step.

Shapes (B robots, n neurons, n_in inputs), every robot with its own parameters:
``tau`` (B, n) in control steps, >= 1; ``theta`` (B, n); ``W`` (B, n, n) with ``W[b, i, j]``
the weight from neuron j to neuron i; ``V`` (B, n, n_in) with ``V[b, i, k]`` the weight from
input k to neuron i; state ``gamma`` (B, n); activities (B, n) in (0, 1).

Public API::

    net = CTRNN(tau, theta, W, V, w_mask=None, v_mask=None, clamp_mask=None, clamp_values=None)
    net.reset(gamma0=None) -> activity (B, n)     # gamma0 (B, n); default: the last one given (zeros)
    net.step(inputs)       -> activity (B, n)     # inputs (B, n_in)
    net.gamma, net.activity                       # current state and activity

Masks (n, n) and (n, n_in), boolean: weights outside them are set to zero at construction.
Clamping: neurons in ``clamp_mask`` (n,) have their activity held at ``clamp_values`` (B, n)
(entries outside the mask ignored) for the whole trial; their gamma is still integrated but,
since other neurons only see activities, it has no effect.

``step`` and ``reset`` return the network's own activity buffer, overwritten in place at the
next step (no allocation per step): copy it to keep a history.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["CTRNN"]


def _batched(name: str, value: ArrayLike, shape: tuple[int, ...]) -> np.ndarray:
    """Return ``value`` as a new C-contiguous float64 array of ``shape`` (broadcasting allowed)."""
    arr = np.asarray(value, dtype=np.float64)
    try:
        out = np.broadcast_to(arr, shape)
    except ValueError:
        raise ValueError(f"{name} has shape {arr.shape}, expected {shape}") from None
    out = np.array(out, dtype=np.float64, order="C")
    if not np.all(np.isfinite(out)):
        raise ValueError(f"{name} has non-finite values")
    return out


def _mask(name: str, value: ArrayLike | None, shape: tuple[int, int]) -> np.ndarray:
    if value is None:
        return np.ones(shape, dtype=bool)
    arr = np.asarray(value)
    if arr.shape != shape or arr.dtype != bool:
        raise ValueError(f"{name} must be a boolean array of shape {shape}, got {arr.dtype} {arr.shape}")
    return arr


class CTRNN:
    """B independent CTRNNs of n neurons and n_in inputs, stepped together (see module doc)."""

    def __init__(
        self,
        tau: ArrayLike,
        theta: ArrayLike,
        W: ArrayLike,
        V: ArrayLike,
        *,
        w_mask: ArrayLike | None = None,
        v_mask: ArrayLike | None = None,
        clamp_mask: ArrayLike | None = None,
        clamp_values: ArrayLike | None = None,
    ) -> None:
        W = np.asarray(W, dtype=np.float64)
        V = np.asarray(V, dtype=np.float64)
        if W.ndim != 3 or W.shape[1] != W.shape[2]:
            raise ValueError(f"W has shape {W.shape}, expected (B, n, n)")
        B, n = W.shape[0], W.shape[1]
        if V.ndim != 3 or V.shape[:2] != (B, n):
            raise ValueError(f"V has shape {V.shape}, expected (B, n, n_in) = ({B}, {n}, n_in)")
        n_in = V.shape[2]
        self.B, self.n, self.n_in = B, n, n_in
        tau = _batched("tau", tau, (B, n))
        if np.any(tau < 1.0):
            raise ValueError(f"tau has values below 1 (min {tau.min()!r}); Euler with dt = 1 step needs tau >= 1")
        self.tau = tau
        self.theta = _batched("theta", theta, (B, n))
        w_mask = _mask("w_mask", w_mask, (n, n))
        v_mask = _mask("v_mask", v_mask, (n, n_in))
        # One (B, n, n + n_in) matrix [W V] acting on the stacked vector [A; I].
        self._M = np.ascontiguousarray(
            np.concatenate([np.where(w_mask, _batched("W", W, (B, n, n)), 0.0),
                            np.where(v_mask, _batched("V", V, (B, n, n_in)), 0.0)], axis=2))
        self._inv_tau = 1.0 / self.tau
        self._decay = 1.0 - self._inv_tau
        self._x = np.zeros((B, n + n_in, 1))          # [A(t); I(t)]
        self._drive = np.zeros((B, n, 1))
        self.gamma = np.zeros((B, n))
        self.activity = np.zeros((B, n))
        if clamp_mask is None:
            self._clamp_idx = np.zeros(0, dtype=np.intp)
        else:
            cm = np.asarray(clamp_mask)
            if cm.shape != (n,) or cm.dtype != bool:
                raise ValueError(f"clamp_mask must be a boolean array of shape ({n},), got {cm.dtype} {cm.shape}")
            self._clamp_idx = np.flatnonzero(cm)
        if self._clamp_idx.size:
            if clamp_values is None:
                raise ValueError("clamp_mask is set but clamp_values is None")
            cv = _batched("clamp_values", clamp_values, (B, n))[:, self._clamp_idx]
            if np.any((cv < 0.0) | (cv > 1.0)):
                raise ValueError("clamp_values of clamped neurons must lie in [0, 1]")
            self._clamp_vals = np.ascontiguousarray(cv)
        self._gamma0 = np.zeros((B, n))
        self.reset()

    @property
    def W(self) -> np.ndarray:
        """Masked recurrent weights (B, n, n), W[b, i, j] from neuron j to neuron i (view)."""
        return self._M[:, :, : self.n]

    @property
    def V(self) -> np.ndarray:
        """Masked input weights (B, n, n_in), V[b, i, k] from input k to neuron i (view)."""
        return self._M[:, :, self.n :]

    def _update_activity(self) -> None:
        a = self.activity
        np.add(self.gamma, self.theta, out=a)
        np.negative(a, out=a)
        np.exp(a, out=a)
        a += 1.0
        np.reciprocal(a, out=a)
        if self._clamp_idx.size:
            a[:, self._clamp_idx] = self._clamp_vals
        self._x[:, : self.n, 0] = a

    def reset(self, gamma0: ArrayLike | None = None) -> np.ndarray:
        """Set gamma(0) (B, n) (default: the last gamma0 given, initially zeros); return A(0)."""
        if gamma0 is not None:
            self._gamma0 = _batched("gamma0", gamma0, (self.B, self.n))
        self.gamma[...] = self._gamma0
        self._update_activity()
        return self.activity

    def step(self, inputs: np.ndarray) -> np.ndarray:
        """Advance one control step with inputs I(t) (B, n_in); return A(t+1) (B, n)."""
        inputs = np.asarray(inputs)
        if inputs.shape != (self.B, self.n_in):
            raise ValueError(f"inputs have shape {inputs.shape}, expected ({self.B}, {self.n_in})")
        self._x[:, self.n :, 0] = inputs
        d = self._drive
        np.matmul(self._M, self._x, out=d)           # W A(t) + V I(t)
        d2 = d[:, :, 0]
        d2 *= self._inv_tau
        self.gamma *= self._decay
        self.gamma += d2
        self._update_activity()
        return self.activity
