"""One-hidden-layer tanh network trained by Levenberg-Marquardt with Bayesian regularisation.

The training reproduces MATLAB's ``trainbr`` (Foresee & Hagan 1997, MacKay 1992):

* objective ``F = beta * E_D + alpha * E_W`` with ``E_D = sum(e^2)`` over the training targets
  (scaled to [-1, 1]) and ``E_W = sum(w^2)`` over *all* weights and biases;
* Gauss-Newton Hessian ``H = 2 beta J^T J + 2 alpha I``; a Levenberg-Marquardt step solves
  ``(beta J^T J + (alpha + mu) I) dw = -(beta J^T e + alpha w)`` (the factor 2 cancels);
  accepted if ``F`` decreases, then ``mu *= mu_dec`` (floored at 1e-20), else ``mu *= mu_inc``
  and retried; training stops at ``max_epochs``, ``mu > mu_max`` or ``|grad F| < min_grad``;
* after each accepted step, with the Jacobian and the (alpha, beta) of that step,
  ``gamma = N_w - 2 alpha tr(H^-1) = N_w - alpha tr((beta J^T J + alpha I)^-1)``, then
  ``alpha = gamma / (2 E_W)`` and ``beta = (n - gamma) / (2 E_D)`` with the new ``E_W, E_D``
  (``alpha = 1`` if ``E_W = 0``, ``beta = 1`` if ``E_D = 0``); start ``alpha = 0, beta = 1``,
  ``gamma = N_w``. Safeguard absent from trainbr: ``gamma`` is clipped to ``[0, N_w]`` and
  ``n - gamma`` to at least ``1e-3 n``, which only acts when there are fewer targets than weights.

Implementation: all (hidden size, initialisation) candidates are trained *simultaneously* as one
batch in torch (float64), each network padded to the largest hidden size with all-zero units.
A zero unit stays exactly zero (its Jacobian columns and its gradient vanish), so every network
follows its own, unpadded trainbr trajectory; ``N_w`` and the trace count only its own weights.
Finished networks drop out of the batch. The Jacobian is the closed-form one of a one-hidden-layer
network. Weights start from Nguyen-Widrow (as MATLAB's ``initnw``), drawn from the seed.

Data split: a seeded random permutation into training / validation / test (``dividerand``-like);
the training set alone drives the optimisation (no validation stop: trainbr does not use one),
the validation NRMSE selects the hidden size and initialisation, the test NRMSE is only reported.
"""

from __future__ import annotations

import math
from typing import TypedDict

import numpy as np
import numpy.typing as npt
import torch
from sklearn.base import BaseEstimator, RegressorMixin

from models._typing import FloatArray, IntArray
from models.rom.box import bounds_problems, resolve_bounds, to_unit_box
from models.rom.floor import active_mask, apply_floor, check_cutoff, live_mask, output_limits
from models.rom.metrics import nrmse_pct
from models.rom.validation import check_fitted, validated_x, validated_xy

_DT = torch.float64


class _Net(TypedDict):
    """One trained network of a bucket: weights (scaled units) and its trainbr figures."""

    w1: FloatArray  # (h, m)
    b1: FloatArray  # (h,)
    w2: FloatArray  # (h,)
    b2: float
    gamma: float  # effective number of parameters
    alpha: float  # weight-decay hyper-parameter
    beta: float  # noise-precision hyper-parameter
    epochs: int
#: hidden sizes trained together in one padded batch (bounds the padding waste)
BUCKET = 4


def _nguyen_widrow(
    rng: np.random.Generator, hidden: int, n_inputs: int
) -> tuple[FloatArray, FloatArray, FloatArray, float]:
    """Nguyen-Widrow hidden weights for inputs in [-1, 1], small uniform output weights."""
    scale = 0.7 * hidden ** (1.0 / n_inputs)
    w1 = rng.uniform(-1.0, 1.0, size=(hidden, n_inputs))
    w1 *= scale / np.linalg.norm(w1, axis=1, keepdims=True)
    b1 = scale * rng.uniform(-1.0, 1.0, size=hidden)
    w2 = rng.uniform(-0.5, 0.5, size=hidden)
    b2 = float(rng.uniform(-0.5, 0.5))
    return w1, b1, w2, b2


class _Batch:
    """Unpacks a (B, N_w) weight batch of networks padded to ``hidden`` units."""

    def __init__(self, hidden: int, n_inputs: int) -> None:
        self.h = hidden
        self.m = n_inputs
        self.n_w = hidden * (n_inputs + 2) + 1

    def split(self, w: torch.Tensor) -> tuple[torch.Tensor, ...]:
        h, m = self.h, self.m
        w1 = w[:, : h * m].reshape(-1, h, m)
        b1 = w[:, h * m : h * m + h]
        w2 = w[:, h * m + h : h * m + 2 * h]
        b2 = w[:, -1]
        return w1, b1, w2, b2

    def forward(self, w: torch.Tensor, u: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Outputs (B, n) and hidden activations (B, n, H) for inputs u (n, M)."""
        w1, b1, w2, b2 = self.split(w)
        a = torch.tanh(torch.matmul(u, w1.transpose(1, 2)) + b1[:, None, :])
        out = torch.matmul(a, w2[:, :, None])[:, :, 0] + b2[:, None]
        return out, a

    def jacobian(self, w: torch.Tensor, u: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        """d out / d w, shape (B, n, N_w), closed form."""
        _, _, w2, _ = self.split(w)
        bsz, n, h = a.shape
        d = (1.0 - a * a) * w2[:, None, :]  # (B, n, H): d out / d b1
        dw1 = (d[:, :, :, None] * u[None, :, None, :]).reshape(bsz, n, h * self.m)
        ones = torch.ones((bsz, n, 1), dtype=_DT)
        return torch.cat([dw1, d, a, ones], dim=2)


def _residuals(out: torch.Tensor, t: torch.Tensor, censored: torch.Tensor) -> torch.Tensor:
    """``out - t``; a censored sample (its target at the floor) counts only when above it."""
    r = out - t[None, :]
    return torch.where(censored[None, :] & (r < 0.0), torch.zeros_like(r), r)


def _normal_matrices(batch: _Batch, w: torch.Tensor, u: torch.Tensor, a: torch.Tensor,
                     r: torch.Tensor, censored: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``J^T J`` and ``J^T r`` at ``w`` (a censored sample below its floor has a zero row)."""
    jac = batch.jacobian(w, u, a)
    jac = torch.where(censored[None, :, None] & (r[:, :, None] == 0.0), 0.0, jac)
    return jac.transpose(1, 2) @ jac, (jac.transpose(1, 2) @ r[:, :, None])[:, :, 0]


def _trainbr(
    batch: _Batch,
    u: torch.Tensor,
    t: torch.Tensor,
    w0: torch.Tensor,
    mask: torch.Tensor,
    *,
    max_epochs: int,
    mu0: float,
    mu_dec: float,
    mu_inc: float,
    mu_max: float,
    min_grad: float,
    censored: torch.Tensor | None = None,
) -> dict[str, torch.Tensor]:
    """Batched trainbr; returns final weights, alpha, beta, gamma, epochs per network.

    As MATLAB's trainbr: start ``gamma = N_w``, ``alpha = N_w / (2 E_W)``,
    ``beta = (n - N_w) / (2 E_D)`` at the initial weights; after each accepted LM step the
    Jacobian is recomputed at the accepted weights, then ``gamma`` (with the alpha, beta of the
    step), ``alpha`` and ``beta`` are updated. One loop iteration is one LM trial for every
    unfinished network (a rejected trial is retried with ``mu * mu_inc``, same Jacobian, as
    trainbr's inner loop). Updates are masked with ``torch.where`` rather than gathering active
    rows: cheaper in dispatch overhead than it wastes in arithmetic for batches this small.
    ``censored`` (bool, (n,)) marks targets at the output floor: one-sided residuals.
    """
    bsz, n_w = w0.shape
    n = float(u.shape[0])
    cens = torch.zeros(u.shape[0], dtype=torch.bool) if censored is None else censored
    n_eff = mask.sum(dim=1)
    pad_diag = torch.diag_embed(1.0 - mask)
    eye = torch.eye(n_w, dtype=_DT)
    eye_b = eye.expand(bsz, n_w, n_w)

    def hyper(jtj, alpha, beta, e_d, e_w):
        """gamma from the trace of (beta J^T J + alpha I)^-1, then the new alpha and beta."""
        l_g, info_g = torch.linalg.cholesky_ex(beta[:, None, None] * jtj
                                               + alpha[:, None, None] * eye + pad_diag)
        l_inv = torch.linalg.solve_triangular(l_g, eye_b, upper=False)
        tr = ((l_inv * l_inv).sum(dim=1) * mask).sum(dim=1)
        g_new = torch.where(info_g == 0, n_eff - alpha * tr, torch.nan)
        return _alpha_beta(g_new, n_eff, n, e_d, e_w)

    w = w0.clone()
    mu = torch.full((bsz,), mu0, dtype=_DT)
    epochs = torch.zeros(bsz, dtype=torch.int64)
    done = torch.zeros(bsz, dtype=torch.bool)
    out, a = batch.forward(w, u)
    r = _residuals(out, t, cens)
    e_d, e_w = (r * r).sum(dim=1), (w * w).sum(dim=1)
    gamma, alpha, beta = _alpha_beta(n_eff, n_eff, n, e_d, e_w)
    perf = beta * e_d + alpha * e_w
    jtj, jtr = _normal_matrices(batch, w, u, a, r, cens)
    while True:
        rhs = beta[:, None] * jtr + alpha[:, None] * w
        done |= torch.linalg.vector_norm(2.0 * rhs, dim=1) < min_grad
        if bool(done.all()):
            break
        l_s, info = torch.linalg.cholesky_ex(beta[:, None, None] * jtj
                                             + (mu + alpha)[:, None, None] * eye)
        w_new = w - torch.cholesky_solve(rhs[:, :, None], l_s)[:, :, 0] * mask
        out_new, a_new = batch.forward(w_new, u)
        r_new = _residuals(out_new, t, cens)
        e_d_new, e_w_new = (r_new * r_new).sum(dim=1), (w_new * w_new).sum(dim=1)
        acc = (beta * e_d_new + alpha * e_w_new < perf) & ~done & (info == 0)
        rej = ~acc & ~done
        mu = torch.where(rej, mu * mu_inc, mu)
        done |= rej & (mu > mu_max)
        if not bool(acc.any()):
            continue
        acc_c = acc[:, None]
        w = torch.where(acc_c, w_new, w)
        r = torch.where(acc_c, r_new, r)
        a = torch.where(acc[:, None, None], a_new, a)
        e_d, e_w = torch.where(acc, e_d_new, e_d), torch.where(acc, e_w_new, e_w)
        mu = torch.where(acc, torch.clamp(mu * mu_dec, min=1e-20), mu)
        jtj_new, jtr_new = _normal_matrices(batch, w, u, a, r, cens)  # at the accepted weights
        g_new, al_new, be_new = hyper(jtj_new, alpha, beta, e_d, e_w)
        g_new = torch.where(torch.isfinite(g_new), g_new, gamma)
        jtj = torch.where(acc[:, None, None], jtj_new, jtj)
        jtr = torch.where(acc_c, jtr_new, jtr)
        gamma = torch.where(acc, g_new, gamma)
        alpha = torch.where(acc & torch.isfinite(al_new), al_new, alpha)
        beta = torch.where(acc & torch.isfinite(be_new), be_new, beta)
        perf = torch.where(acc, beta * e_d + alpha * e_w, perf)
        epochs = epochs + acc.to(torch.int64)
        done |= epochs >= max_epochs
    return {"w": w, "alpha": alpha, "beta": beta, "gamma": gamma, "epochs": epochs}


def _alpha_beta(gamma: torch.Tensor, n_eff: torch.Tensor, n: float, e_d: torch.Tensor,
                e_w: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(gamma, alpha, beta): ``alpha = gamma / (2 E_W)``, ``beta = (n - gamma) / (2 E_D)``.

    trainbr's rules (alpha = 1 at E_W = 0, beta = 1 at E_D = 0); the one safeguard trainbr lacks:
    gamma clipped to [0, N_w] and ``n - gamma`` to at least ``1e-3 n`` (acts only when there are
    fewer targets than weights, where trainbr's beta would turn negative).
    """
    g = torch.minimum(torch.clamp(gamma, min=0.0), n_eff)
    alpha = torch.where(e_w > 0, g / (2.0 * e_w), torch.ones_like(e_w))
    beta = torch.where(e_d > 0, torch.clamp(n - g, min=1e-3 * n) / (2.0 * e_d),
                       torch.ones_like(e_d))
    return g, alpha, beta


def log_evidence(jtj: FloatArray, e_d: float, e_w: float, alpha: float, beta: float,
                 n: int) -> float:
    """MacKay's log evidence ``ln P(D | alpha, beta)`` of a network at its trained weights.

    With ``F = beta E_D + alpha E_W`` (``E_D = sum e^2``, ``E_W = sum w^2``) and the Gauss-Newton
    Hessian ``H = 2 (beta J^T J + alpha I)``: ``-F - ln det(H) / 2 + (N_w / 2) ln(2 pi)
    - (n / 2) ln(pi / beta) - (N_w / 2) ln(pi / alpha)`` (Foresee & Hagan 1997, eq. 10 ff.).
    """
    n_w = jtj.shape[0]
    if not (alpha > 0.0 and beta > 0.0):  # gamma = 0: no well-determined parameter
        return math.nan
    _, logdet = np.linalg.slogdet(2.0 * (beta * jtj + alpha * np.eye(n_w)))
    return float(-(beta * e_d + alpha * e_w) - 0.5 * logdet + 0.5 * n_w * math.log(2 * math.pi)
                 - 0.5 * n * math.log(math.pi / beta) - 0.5 * n_w * math.log(math.pi / alpha))


class BayesianFFNN(RegressorMixin, BaseEstimator):
    """One-hidden-layer tanh / linear network with trainbr Bayesian regularisation.

    Parameters
    ----------
    hidden : int or None, default None
        Fixed hidden size; None searches ``hidden_range``.
    hidden_range : (int, int), default (2, 20)
        Inclusive range of hidden sizes tried when ``hidden`` is None.
    n_init : int, default 3
        Random initialisations per hidden size.
    seed : int, default 0
        Seeds the data split and the initial weights (bit-reproducible fits).
    max_epochs : int, default 200
        trainbr ``epochs`` (accepted LM steps). MATLAB's default is 1000; 200 already gives
        validation NRMSE ~0.01 % on smooth 2-D maps and keeps the 57-network search in seconds.
    val_fraction, test_fraction : float, default 0.15
        Shares of the data for validation (model selection) and test (report only).
    bounds : array_like of shape (n_features, 2) or None, default None
        Input scaling box mapped to [-1, 1] (and the evaluator's clamp box), e.g.
        ``[[F_lo, F_hi], [w_lo, w_hi]]`` in N and rad/s; None uses the range of all ``X``.
    mu, mu_dec, mu_inc, mu_max : float, default 0.005, 0.1, 10.0, 1e10
        Levenberg-Marquardt damping schedule (trainbr defaults).
    min_grad : float, default 1e-7
        Stop when the gradient norm of ``F`` falls below it.
    output_floor : float or None, default None
        Train only on the samples with ``y > output_floor`` and predict
        ``max(output_floor, network)`` (a dead zone reproduced exactly, see
        :mod:`models.rom.floor`); validation and test errors are those of the floored output.
    input_cutoff : float or None, default None
        Dead zone on the first input [its unit, N for the brakes]: where ``X[:, 0] <=
        input_cutoff`` the output is exactly 0 and those samples are not trained on (they still
        count in the validation and test errors, at their exact 0).

    Attributes
    ----------
    hidden_ : int
        Selected hidden size.
    n_weights_ : int
        ``N_w = hidden_ * (n_features + 2) + 1``.
    gamma_, alpha_, beta_ : float
        Effective number of parameters and the final regularisation hyperparameters.
    log_evidence_ : float
        :func:`log_evidence` of the selected network on its scaled training targets.
    epochs_ : int
        Accepted LM steps of the selected network.
    train_error_, val_error_, test_error_ : float
        NRMSE [%] (:func:`models.rom.metrics.nrmse_pct`) on the three subsets, original units
        (nan for an empty subset).
    val_errors_ : ndarray, shape (n_hidden_candidates, n_init)
        Validation NRMSE [%] of every candidate (rows: ``hidden_candidates_``).
    hidden_candidates_ : ndarray of int64
    W1_ : ndarray, shape (hidden_, n_features); b1_ : (hidden_,); W2_ : (hidden_,); b2_ : float
        Weights acting on scaled inputs/outputs.
    bounds_ : ndarray, shape (n_features, 2)
    y_range_ : ndarray, shape (2,), [unit of y]
        Output scaling: network output -1 / +1 maps to ``y_range_[0]`` / ``y_range_[1]``.
    output_range_ : ndarray, shape (2,), [unit of y]
        Observed output range of the whole design (the packed evaluator's limits, widened by
        :data:`models.rom.floor.OUTPUT_MARGIN`).
    n_features_in_ : int
    """

    def __init__(
        self,
        hidden: int | None = None,
        hidden_range: tuple[int, int] = (2, 20),
        n_init: int = 3,
        seed: int = 0,
        max_epochs: int = 200,
        val_fraction: float = 0.15,
        test_fraction: float = 0.15,
        bounds: npt.ArrayLike | None = None,
        mu: float = 0.005,
        mu_dec: float = 0.1,
        mu_inc: float = 10.0,
        mu_max: float = 1e10,
        min_grad: float = 1e-7,
        output_floor: float | None = None,
        input_cutoff: float | None = None,
    ) -> None:
        self.hidden = hidden
        self.hidden_range = hidden_range
        self.n_init = n_init
        self.seed = seed
        self.max_epochs = max_epochs
        self.val_fraction = val_fraction
        self.test_fraction = test_fraction
        self.bounds = bounds
        self.mu = mu
        self.mu_dec = mu_dec
        self.mu_inc = mu_inc
        self.mu_max = mu_max
        self.min_grad = min_grad
        self.output_floor = output_floor
        self.input_cutoff = input_cutoff

    # -- validation ---------------------------------------------------------------------------
    def _candidates(self, problems: list[str]) -> list[int]:
        def is_int(v: object) -> bool:
            return isinstance(v, (int, np.integer)) and not isinstance(v, bool)

        if self.hidden is not None:
            if not (is_int(self.hidden) and self.hidden >= 1):
                problems.append(f"hidden: expected None or an int >= 1, got {self.hidden!r}")
                return []
            return [int(self.hidden)]
        hr = self.hidden_range
        if not (
            isinstance(hr, (tuple, list))
            and len(hr) == 2
            and all(is_int(v) for v in hr)
            and 1 <= hr[0] <= hr[1]
        ):
            problems.append(f"hidden_range: expected (lo, hi) ints with 1 <= lo <= hi, got {hr!r}")
            return []
        return list(range(int(hr[0]), int(hr[1]) + 1))

    def _check_params(self, n_features: int) -> list[int]:
        problems: list[str] = []
        candidates = self._candidates(problems)
        for name in ("n_init", "max_epochs"):
            v = getattr(self, name)
            if not (isinstance(v, (int, np.integer)) and not isinstance(v, bool) and v >= 1):
                problems.append(f"{name}: expected an int >= 1, got {v!r}")
        if not isinstance(self.seed, (int, np.integer)) or isinstance(self.seed, bool):
            problems.append(f"seed: expected an int, got {self.seed!r}")
        fr = (self.val_fraction, self.test_fraction)
        if not (
            all(isinstance(f, (int, float)) and 0.0 <= f < 1.0 for f in fr) and sum(fr) < 1.0
        ):
            problems.append(
                f"val_fraction/test_fraction: expected values in [0, 1) summing to < 1, got {fr}"
            )
        for name in ("mu", "mu_dec", "mu_inc", "mu_max", "min_grad"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                problems.append(f"{name}: expected a finite float > 0, got {v!r}")
        problems += bounds_problems(self.bounds, n_features)
        if problems:
            raise ValueError("BayesianFFNN: invalid parameters: " + "; ".join(problems))
        return candidates

    def _split(self, n: int) -> tuple[IntArray, IntArray, IntArray]:
        from models.rom.design import split_design  # noqa: PLC0415

        return split_design(n, int(self.seed), self.val_fraction, self.test_fraction)

    # -- sklearn API ----------------------------------------------------------------------------
    def fit(self, X: npt.ArrayLike, y: npt.ArrayLike) -> BayesianFFNN:
        """Split, train every candidate network, select by validation NRMSE.

        Parameters
        ----------
        X : array_like, shape (n_samples, n_features), [input units]
        y : array_like, shape (n_samples,), [output unit]

        Returns
        -------
        self

        Raises
        ------
        ValueError
            Invalid parameters (all listed at once), bad data, or too few samples to split.
        """
        X, y = validated_xy(self, X, y)
        n, m = X.shape
        candidates = self._check_params(m)
        idx_tr, idx_val, idx_te = self._split(n)
        if idx_tr.size < 2:
            raise ValueError(
                f"BayesianFFNN: n_samples = {n} leaves {idx_tr.size} training sample(s) after the "
                f"validation/test split; at least 2 are needed"
            )
        check_cutoff(self.input_cutoff, "BayesianFFNN")
        live = live_mask(X, self.input_cutoff)
        if live is not None:  # the dead zone is exact: nothing to learn there
            idx_tr = idx_tr[live[idx_tr]]
        self.bounds_ = resolve_bounds(self.bounds, X)
        self.output_range_ = np.array([float(y.min()), float(y.max())])
        # the dead zone: samples at the floor are censored (the network only has to stay at or
        # below the floor there), the output scaling spans the active samples
        active = active_mask(y[idx_tr], self.output_floor, "BayesianFFNN")
        y_act = y[idx_tr][active]
        y_tr = y[idx_tr] if self.output_floor is None else np.maximum(y[idx_tr],
                                                                        self.output_floor)
        y_lo, y_hi = float(y_act.min()), float(y_act.max())
        if y_hi <= y_lo:
            y_lo, y_hi = y_lo - 1.0, y_hi + 1.0
        self.y_range_ = np.array([y_lo, y_hi])
        u_all = self._scale_x(X)

        rng = np.random.default_rng([int(self.seed), 1])
        n_init = int(self.n_init)
        inits = [_nguyen_widrow(rng, h, m) for h in candidates for _ in range(n_init)]
        hs = [h for h in candidates for _ in range(n_init)]
        u_tr = torch.from_numpy(u_all[idx_tr])
        t_tr = torch.from_numpy(self._scale_y(y_tr))
        cens = torch.from_numpy(~active)
        nets: list[_Net] = []
        for lo in range(0, len(candidates), BUCKET):
            sel = [i for i, h in enumerate(hs) if h in candidates[lo : lo + BUCKET]]
            nets.extend(self._train_bucket([hs[i] for i in sel], [inits[i] for i in sel], u_tr,
                                           t_tr, cens))
        pred_all = apply_floor(
            self._unscale_y(np.array([self._forward(net, u_all) for net in nets])),  # (B, n)
            self.output_floor, live,
        )
        sel_idx = idx_val if idx_val.size else idx_tr
        val = np.array([nrmse_pct(y[sel_idx], p[sel_idx]) for p in pred_all])
        val = np.where(np.isfinite(val), val, np.inf)
        best = int(np.argmin(val))
        net = nets[best]
        h = hs[best]
        self.hidden_ = int(h)
        self.hidden_candidates_ = np.asarray(candidates, dtype=np.int64)
        self.val_errors_ = val.reshape(len(candidates), n_init)
        self.W1_, self.b1_, self.W2_ = net["w1"], net["b1"], net["w2"]
        self.b2_ = float(net["b2"])
        self.n_weights_ = int(h * (m + 2) + 1)
        self.gamma_ = float(net["gamma"])
        self.alpha_ = float(net["alpha"])
        self.beta_ = float(net["beta"])
        self.epochs_ = int(net["epochs"])
        self.log_evidence_ = self._log_evidence(net, u_tr, t_tr, cens)
        pred = pred_all[best]
        self.train_error_ = nrmse_pct(y[idx_tr], pred[idx_tr])
        self.val_error_ = nrmse_pct(y[idx_val], pred[idx_val]) if idx_val.size else math.nan
        self.test_error_ = nrmse_pct(y[idx_te], pred[idx_te]) if idx_te.size else math.nan
        return self

    @staticmethod
    def _log_evidence(net: _Net, u: torch.Tensor, t: torch.Tensor,
                      cens: torch.Tensor) -> float:
        """:func:`log_evidence` of one trained network on its (scaled) training targets."""
        w1 = np.asarray(net["w1"])
        batch = _Batch(w1.shape[0], w1.shape[1])
        flat = np.concatenate([w1.ravel(), np.asarray(net["b1"]), np.asarray(net["w2"]),
                               [float(net["b2"])]])
        w = torch.from_numpy(flat)[None, :]
        out, a = batch.forward(w, u)
        r = _residuals(out, t, cens)
        jtj, _ = _normal_matrices(batch, w, u, a, r, cens)
        return log_evidence(jtj[0].numpy(), float((r * r).sum()), float((w * w).sum()),
                            float(net["alpha"]), float(net["beta"]),
                            int(u.shape[0]))

    @staticmethod
    def _forward(net: _Net, u: FloatArray) -> FloatArray:
        w1, b1, w2, b2 = net["w1"], net["b1"], net["w2"], net["b2"]
        z = np.tanh(u @ w1.T + b1) @ w2 + b2
        return np.asarray(z, dtype=np.float64)

    def _train_bucket(
        self,
        hs: list[int],
        inits: list[tuple[FloatArray, FloatArray, FloatArray, float]],
        u_tr: torch.Tensor,
        t_tr: torch.Tensor,
        cens: torch.Tensor,
    ) -> list[_Net]:
        """Train networks of (possibly different) hidden sizes ``hs`` as one padded batch."""
        m = u_tr.shape[1]
        h_max = max(hs)
        batch = _Batch(h_max, m)
        w0 = np.zeros((len(hs), batch.n_w))
        mask = np.zeros_like(w0)
        o_b1, o_w2 = h_max * m, h_max * m + h_max
        for row, (h, (w1, b1, w2, b2)) in enumerate(zip(hs, inits, strict=True)):
            w1p = np.zeros((h_max, m))
            w1p[:h] = w1
            w0[row, :o_b1] = w1p.ravel()
            w0[row, o_b1 : o_b1 + h] = b1
            w0[row, o_w2 : o_w2 + h] = w2
            w0[row, -1] = b2
            mask[row, : h * m] = 1.0
            mask[row, o_b1 : o_b1 + h] = 1.0
            mask[row, o_w2 : o_w2 + h] = 1.0
            mask[row, -1] = 1.0
        with torch.no_grad():
            res = _trainbr(
                batch,
                u_tr,
                t_tr,
                torch.from_numpy(w0),
                torch.from_numpy(mask),
                max_epochs=int(self.max_epochs),
                mu0=float(self.mu),
                mu_dec=float(self.mu_dec),
                mu_inc=float(self.mu_inc),
                mu_max=float(self.mu_max),
                min_grad=float(self.min_grad),
                censored=cens,
            )
        w = res["w"].numpy()
        nets: list[_Net] = []
        for row, h in enumerate(hs):
            nets.append(
                {
                    "w1": w[row, :o_b1].reshape(h_max, m)[:h].copy(),
                    "b1": w[row, o_b1 : o_b1 + h].copy(),
                    "w2": w[row, o_w2 : o_w2 + h].copy(),
                    "b2": float(w[row, -1]),
                    "gamma": float(res["gamma"][row]),
                    "alpha": float(res["alpha"][row]),
                    "beta": float(res["beta"][row]),
                    "epochs": int(res["epochs"][row]),
                }
            )
        return nets

    def _scale_x(self, X: FloatArray) -> FloatArray:
        return to_unit_box(X, self.bounds_)

    def _scale_y(self, y: FloatArray) -> FloatArray:
        lo, hi = self.y_range_
        scaled: FloatArray = (2.0 * y - (lo + hi)) / (hi - lo)
        return scaled

    def _unscale_y(self, z: FloatArray) -> FloatArray:
        lo, hi = self.y_range_
        unscaled: FloatArray = lo + 0.5 * (z + 1.0) * (hi - lo)
        return unscaled

    def predict(self, X: npt.ArrayLike) -> FloatArray:
        """Network output in the units of ``y``.

        Parameters
        ----------
        X : array_like, shape (n_samples, n_features), [input units]

        Returns
        -------
        ndarray, shape (n_samples,), [output unit]

        Raises
        ------
        models.rom.validation.RomNotFittedError
            Before ``fit`` (a :class:`models.errors.NotFittedError`).
        """
        check_fitted(self)
        X = validated_x(self, X)
        z = np.tanh(self._scale_x(X) @ self.W1_.T + self.b1_) @ self.W2_ + self.b2_
        return apply_floor(self._unscale_y(z), self.output_floor, live_mask(X, self.input_cutoff))

    def to_packed(self) -> FloatArray:
        """Flat float64 array for :func:`models.rom.evaluator.evaluate_packed` (2 inputs only)."""
        from models.rom.evaluator import pack_ffnn  # noqa: PLC0415  (evaluator owns the format)

        check_fitted(self)
        return pack_ffnn(
            self.bounds_, (float(self.y_range_[0]), float(self.y_range_[1])),
            self.W1_, self.b1_, self.W2_, self.b2_, self.output_floor, self.input_cutoff,
            output_limits(self.output_range_),
        )

    def to_torch(self) -> torch.nn.Module:
        """Eager torch module (float64) computing :meth:`predict` on (n, n_features) tensors."""
        check_fitted(self)
        h, m = self.W1_.shape
        lo, hi = self.bounds_[:, 0], self.bounds_[:, 1]
        # named layers: Sequential's [] is typed as Module, whose .weight mypy cannot call
        unit_box, hidden = torch.nn.Linear(m, m), torch.nn.Linear(m, h)
        output = torch.nn.Linear(h, 1)
        net = torch.nn.Sequential(unit_box, hidden, torch.nn.Tanh(), output).to(_DT)
        with torch.no_grad():
            unit_box.weight.copy_(torch.from_numpy(np.diag(2.0 / (hi - lo))))
            unit_box.bias.copy_(torch.from_numpy(-(lo + hi) / (hi - lo)))
            hidden.weight.copy_(torch.from_numpy(self.W1_))
            hidden.bias.copy_(torch.from_numpy(self.b1_))
            y_lo, y_hi = self.y_range_
            half = 0.5 * (y_hi - y_lo)
            output.weight.copy_(torch.from_numpy(half * self.W2_[None, :]))
            output.bias.copy_(torch.tensor([y_lo + half * (self.b2_ + 1.0)], dtype=_DT))
        if self.output_floor is not None:
            net.append(torch.nn.Threshold(float(self.output_floor), float(self.output_floor)))
        if self.input_cutoff is not None:
            return _DeadZone(net, float(self.input_cutoff)).eval()
        return net.eval()


class _DeadZone(torch.nn.Module):
    """``net(x)`` where ``x[:, 0] > cutoff``, exactly 0 elsewhere (the ``input_cutoff``)."""

    def __init__(self, net: torch.nn.Module, cutoff: float) -> None:
        super().__init__()
        self.net = net
        self.cutoff = float(cutoff)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out: torch.Tensor = self.net(x)
        return torch.where(x[:, :1] > self.cutoff, out, torch.zeros_like(out))
