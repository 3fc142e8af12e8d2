r"""MiFRENN: Treesatayapun's multi-input fuzzy-rules-emulated network, as a reusable module.

It knows no robot. Layers, for an input :math:`x\in\mathbb R^{m}`:

1. **Linguistic membership functions** per input *i*, with centres
   :math:`c_{i1}<\dots<c_{iK_i}` and spread :math:`\sigma_i`: Gaussian inside,
   :math:`\mu_{ij}(x_i)=\exp(-(x_i-c_{ij})^2/2\sigma_i^2)`, sigmoid at the ends,
   :math:`\mu_{i1}=S(-2(x_i-c_{i1})/\sigma_i)`, :math:`\mu_{iK}=S(2(x_i-c_{iK})/\sigma_i)` with
   :math:`S(z) = \min(1, 2/(1+e^{-z}))`, so the end sets equal 1 beyond their centres
   and fall like the Gaussians inside ("negative big" / "positive big").
2. **Rules**: one per combination of sets, :math:`R_k: \text{IF } x_1 \text{ is } A_{1k_1}
   \text{ AND} \dots \text{ THEN } y = \beta_k`; firing strength by product,
   :math:`\phi_k = \prod_i \mu_{ik_i}(x_i)`, normalised :math:`\bar\phi_k=\phi_k/\sum_l\phi_l`
   (``normalize=True``, the default).
3. **Linear consequences**: :math:`y = \beta\,\bar\phi` (one row of β per output: several
   MISO networks sharing their antecedents).

**Learning.** For a target :math:`y^*` and :math:`E=\tfrac12\|y^*-y\|^2`,
:math:`\partial y/\partial\beta_k=\bar\phi_k`, so the gradient step is
:math:`\beta \leftarrow \beta + \eta\,e\,\bar\phi^\top`. It changes the output by
:math:`\eta\|\bar\phi\|^2 e`, so the error becomes :math:`(1-\eta\|\bar\phi\|^2)e`: it
**decreases iff** :math:`0<\eta<2/\|\bar\phi\|^2` (:meth:`MiFRENN.rate_bound`); updates clip η
to ``rate_safety`` times that bound. After each step β is **projected** on the box
``[beta_min, beta_max]`` (element-wise clipping, the Euclidean projection on a box).

**An output that ignores inputs** (``ignores``): with normalised firing,
:math:`\bar\phi_k = \prod_i \bar\mu_{ik_i}` (each input's memberships normalised on their own), so
an output whose consequents do not vary along an input *i* (the same β for every set of *i*) does
not depend on it: :math:`y = \sum_{k_S}\gamma_{k_S}\prod_{i\in S}\bar\mu_{ik_i}`. Its descent step
keeps that tie: it moves each consequent along the *marginal* firing
:math:`g_k = \sum_{k' : k'_S = k_S}\bar\phi_{k'}` (the firing summed over the ignored inputs' sets)
instead of :math:`\bar\phi_k`; the output at x then changes by :math:`-\eta\,\varepsilon\,s\,(g\cdot\bar\phi)`,
:math:`g\cdot\bar\phi = \sum_{k_S}(\prod_{i\in S}\bar\mu_{ik_i})^2`, and the decrease bound becomes
:math:`2/\sum_j s_j^2\,(g_j\cdot\bar\phi)`. What it is for: docs/mifrenn.md §9 (the plane angle does
not depend on how hard the tip presses).
"""

from __future__ import annotations

import copy
import itertools
import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import numpy as np

from .._io import atomic_write
from .._linalg import dot as _dot  # a · b in index order, no BLAS (the kernel's seq_dot)
from ..exceptions import ParameterError, SofttipError

__all__ = ["MiFRENN", "MAX_CONSEQUENTS"]

MAX_CONSEQUENTS = 100_000
"""Most rules × outputs of a network (its rule table, and the consequents a rollout logs every sample)."""


def _sum(a: list[float]) -> float:
    """``a[0] + a[1] + ...`` in index order (the kernel's ``seq_sum``)."""
    acc = 0.0
    for v in a:
        acc += v
    return acc


class MiFRENN:
    """A multi-input fuzzy-rules-emulated network with ``n_outputs`` MISO outputs.

    Args:
        centers: For each input, the centres of its linguistic sets (at least 2, increasing).
        widths: Spread σ of each input's sets (default: the mean spacing of its centres).
        n_outputs: Number of outputs (rows of β).
        normalize: Use normalised firing strengths (they sum to one).
        beta_bounds: The box ``(beta_min, beta_max)`` that β is projected on.
        rate_safety: Fraction (0, 1) of the decrease bound 2/‖φ̄‖² that an update may use.
        labels: Optional names of each input's sets, for rule tables.
        ignores: For each output, the inputs (indices) it does not depend on (module docstring);
            None: every output reads every input. Needs ``normalize=True``.

    """

    def __init__(self, centers: Sequence[Sequence[float]], widths: Sequence[float] | None = None,
                 n_outputs: int = 1, *, normalize: bool = True, beta_bounds: tuple[float, float] = (-10.0, 10.0),
                 rate_safety: float = 0.5, labels: Sequence[Sequence[str]] | None = None,
                 ignores: Sequence[Sequence[int]] | None = None) -> None:
        self.centers = [np.array(c, dtype=float) for c in centers]
        if not self.centers:
            raise ParameterError("centers", centers, "at least one input")
        for i, c in enumerate(self.centers):
            if c.ndim != 1 or c.size < 2 or not np.all(np.isfinite(c)) or np.any(np.diff(c) <= 0):
                raise ParameterError(f"centers[{i}]", c.tolist(), "two or more finite, increasing centres")
        if widths is None:
            widths = [float(np.mean(np.diff(c))) for c in self.centers]
        self.widths = np.array(widths, dtype=float)
        if self.widths.shape != (len(self.centers),) or not np.all(self.widths > 0) or not np.all(
                np.isfinite(self.widths)):
            raise ParameterError("widths", widths, f"{len(self.centers)} positive spreads")
        if isinstance(n_outputs, bool) or not isinstance(n_outputs, (int, np.integer)) or not 1 <= n_outputs <= 1000:
            raise ParameterError("n_outputs", n_outputs, "an integer in [1, 1000]")
        lo, hi = (float(b) for b in beta_bounds)
        if not (lo < hi):
            raise ParameterError("beta_bounds", beta_bounds, "(beta_min, beta_max) with beta_min < beta_max")
        if not 0.0 < rate_safety < 1.0:
            raise ParameterError("rate_safety", rate_safety, "a value in (0, 1)")
        self.n_outputs = int(n_outputs)
        self.normalize = bool(normalize)
        self.beta_bounds = (lo, hi)
        self.rate_safety = float(rate_safety)
        self.sizes = tuple(c.size for c in self.centers)
        self.n_rules = math.prod(self.sizes)
        if self.n_rules * self.n_outputs > MAX_CONSEQUENTS:  # before the rule table is built
            raise ParameterError("centers", f"{' × '.join(map(str, self.sizes))} sets, {self.n_outputs} outputs",
                                 f"at most {MAX_CONSEQUENTS} rules × outputs (the network's table and its logged "
                                 "consequents grow with the product)")
        self.rule_index = np.array(list(itertools.product(*[range(k) for k in self.sizes])), dtype=int)
        self.rule_centers = np.array([[self.centers[i][j] for i, j in enumerate(idx)] for idx in self.rule_index])
        self.labels = [list(lab) for lab in labels] if labels is not None else [
            [f"A{i}{j}" for j in range(k)] for i, k in enumerate(self.sizes)]
        self.beta = np.zeros((self.n_outputs, self.n_rules))
        self._cache_key: np.ndarray | None = None  # the last input and its firing strengths
        self._c_all = np.concatenate(self.centers)
        self._inv_s_all = np.repeat(1.0 / self.widths, self.sizes)
        bounds = np.concatenate([[0], np.cumsum(self.sizes)])
        self._slices = [(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:], strict=False)]
        self._ends = [(a, b - 1) for a, b in self._slices]
        self._inner = [j for a, b in self._slices for j in range(a + 1, b - 1)]  # the Gaussian (not end) sets
        self._cache_phi = np.zeros(0)
        self.ignores, self.groups = self._groups(ignores)
        for a in (*self.centers, self.widths, self.rule_index, self.rule_centers, self._c_all, self._inv_s_all):
            a.setflags(write=False)  # fixed antecedents (copies share them); only beta is tuned

    def _groups(self, ignores) -> tuple[tuple[tuple[int, ...], ...] | None, np.ndarray | None]:
        """``(ignores, groups)``: per output, each rule's group (its indices on the inputs read), or None."""
        if ignores is None or not any(len(ig) for ig in ignores):
            return None, None
        ign = tuple(tuple(sorted({int(i) for i in ig})) for ig in ignores)
        if len(ign) != self.n_outputs or any(not 0 <= i < len(self.centers) for ig in ign for i in ig):
            raise ParameterError("ignores", ignores, f"{self.n_outputs} lists of input indices in "
                                 f"0..{len(self.centers) - 1}")
        if not self.normalize:
            raise ParameterError("ignores", ignores, "normalised firing (normalize=True): only then does an "
                                 "output with consequents tied along an input not depend on it")
        groups = np.zeros((self.n_outputs, self.n_rules), dtype=int)
        for j, ig in enumerate(ign):
            keep = [i for i in range(len(self.centers)) if i not in ig]
            for k, idx in enumerate(self.rule_index):
                g = 0
                for i in keep:
                    g = g * self.sizes[i] + int(idx[i])
                groups[j, k] = g
        groups.setflags(write=False)
        return ign, groups

    def descent_directions(self, x: Sequence[float]) -> list[list[float]]:
        r"""Per output, the direction its consequents move in a descent step: :math:`\bar\phi`, or the marginal g.

        g (module docstring) is summed in rule order, a running sum per group (the kernel's order).
        """
        phi = self.firing(x).tolist()
        if self.groups is None:
            return [phi] * self.n_outputs
        out = []
        for row in self.groups.tolist():
            acc = [0.0] * (max(row) + 1)
            for g, p in zip(row, phi, strict=True):
                acc[g] += p
            out.append([acc[g] for g in row])
        return out

    def _descent_norm(self, x, s: list[float]) -> float:
        """The residual's first-order change per unit rate and residual: ``|s|²|φ̄|²``, or Σ s_j² (g_j·φ̄)."""
        phi = self.firing(x).tolist()
        if self.groups is None:
            return _dot(s, s) * _dot(phi, phi)
        q = [_dot(g, phi) for g in self.descent_directions(x)]
        return _sum([s[j] * s[j] * q[j] for j in range(self.n_outputs)])

    @property
    def n_inputs(self) -> int:
        """Number of inputs."""
        return len(self.centers)

    # --- forward pass --------------------------------------------------------------------
    def memberships(self, x: Sequence[float]) -> list[np.ndarray]:
        """Degrees of membership of each input in each of its sets."""
        x = self._x(x)
        return [self._mu(float(xi), c, float(s)) for xi, c, s in zip(x, self.centers, self.widths, strict=False)]

    @staticmethod
    def _mu(xi: float, c: np.ndarray, s: float) -> np.ndarray:
        d = (xi - c) / s
        z = -0.5 * d * d
        mu = np.array([math.exp(v) for v in z])  # libm's exp, as firing() and the kernel
        mu[0] = min(1.0, 2.0 / (1.0 + math.exp(min(700.0, 2.0 * d[0]))))
        mu[-1] = min(1.0, 2.0 / (1.0 + math.exp(min(700.0, -2.0 * d[-1]))))
        return mu

    def firing(self, x: Sequence[float]) -> np.ndarray:
        r"""Rule firing strengths :math:`\bar\phi(x)` (normalised if the network is).

        The result of the last input is cached (a controller evaluates and updates at the same
        input); the returned array is read-only.
        """
        xs = self._x(x)
        if self._cache_key is not None and np.array_equal(xs, self._cache_key):
            return self._cache_phi
        # all sets of all inputs in one vectorised pass, then the sigmoid ends and the product
        d = (np.repeat(xs, self.sizes) - self._c_all) * self._inv_s_all
        # the inner sets' Gaussians with libm's exp (math.exp), as the kernel's std::exp: numpy's SIMD
        # exp differs in the last bit on some CPUs, and a learning gate can turn that into a different run
        z = -0.5 * d * d
        mu_all = np.empty_like(d)
        for j in self._inner:
            mu_all[j] = math.exp(z[j])
        for i0, i1 in self._ends:
            mu_all[i0] = min(1.0, 2.0 / (1.0 + math.exp(min(700.0, 2.0 * float(d[i0])))))
            mu_all[i1] = min(1.0, 2.0 / (1.0 + math.exp(min(700.0, -2.0 * float(d[i1])))))
        phi = None
        for a, b in self._slices:
            mu = mu_all[a:b]
            phi = mu if phi is None else np.multiply.outer(phi, mu).reshape(-1)
        if self.normalize:
            total = _sum(phi.tolist())  # in index order, as the kernel (numpy's pairwise order varies)
            phi = phi / total if total > 1e-300 else np.full(self.n_rules, 1.0 / self.n_rules)
        phi.setflags(write=False)
        self._cache_key, self._cache_phi = xs.copy(), phi
        return phi

    def __call__(self, x: Sequence[float]) -> np.ndarray:
        """The outputs y (n_outputs,) at input x."""
        phi = self.firing(x).tolist()
        return np.array([_dot(row, phi) for row in self.beta.tolist()])

    def grad_beta(self, x: Sequence[float]) -> np.ndarray:
        r""":math:`\partial y_j/\partial\beta_{jk} = \bar\phi_k`, the same for every output row."""
        return self.firing(x)

    # --- knowledge -------------------------------------------------------------------------
    def init_from_function(self, f: Callable[[np.ndarray], Sequence[float]]) -> MiFRENN:
        """Set each rule's consequent to ``f`` at the rule's centre (human knowledge as a map)."""
        vals = np.array([np.atleast_1d(f(c)) for c in self.rule_centers], dtype=float)
        if vals.shape != (self.n_rules, self.n_outputs):
            raise ParameterError("f", "knowledge function", f"a map to {self.n_outputs} output(s)")
        self.beta = self._project(vals.T.copy())
        return self

    def init_from_rules(self, table: Mapping[tuple[str, ...], float | Sequence[float]],
                        default: float = 0.0) -> MiFRENN:
        """Set consequents from an IF–THEN table keyed by one set label per input."""
        beta = np.full((self.n_outputs, self.n_rules), float(default))
        for key, val in table.items():
            try:
                idx = tuple(self.labels[i].index(lab) for i, lab in enumerate(key))
            except ValueError:
                raise ParameterError("rule", key, f"labels from {self.labels}") from None
            k = int(np.ravel_multi_index(idx, self.sizes))
            beta[:, k] = np.broadcast_to(np.asarray(val, float), (self.n_outputs,))
        self.beta = self._project(beta)
        return self

    def fit(self, X: np.ndarray, Y: np.ndarray, ridge: float = 1e-9) -> float:
        """Least-squares consequents for samples (X, Y); returns the RMS error of the fit."""
        X = np.atleast_2d(np.asarray(X, float))
        Y = np.asarray(Y, float).reshape(len(X), self.n_outputs)
        Phi = np.array([self.firing(x) for x in X])
        A = Phi.T @ Phi + ridge * np.eye(self.n_rules)
        self.beta = self._project(np.linalg.solve(A, Phi.T @ Y).T)
        return float(np.sqrt(np.mean((Phi @ self.beta.T - Y) ** 2)))

    # --- learning -------------------------------------------------------------------------
    def rate_bound(self, x: Sequence[float]) -> float:
        r"""The largest rate for which a gradient step lowers the squared error: :math:`2/\|\bar\phi\|^2`."""
        phi = self.firing(x)
        return 2.0 / max(_dot(phi, phi), 1e-300)

    def update(self, x: Sequence[float], error: Sequence[float] | float, rate: float) -> float:
        r"""One step :math:`\beta \leftarrow \Pi(\beta + \eta\,e\,\bar\phi^\top)` towards a target.

        Args:
            x: Input.
            error: :math:`e = y^* - y` (n_outputs,), or a pseudo-error from a gradient
                :math:`-\partial E/\partial y`.
            rate: Requested η ≥ 0; clipped to ``rate_safety`` × :meth:`rate_bound`.

        Returns:
            The rate used.

        """
        if not rate >= 0.0:
            raise ParameterError("rate", rate, "a learning rate >= 0")
        phi = self.firing(x)
        eta = min(float(rate), self.rate_safety * 2.0 / max(_dot(phi, phi), 1e-300))
        if self.n_outputs == 1 and np.ndim(error) == 0:
            e = float(error)
            if math.isfinite(e):
                row = self.beta[0]
                row += (eta * e) * phi
                np.clip(row, self.beta_bounds[0], self.beta_bounds[1], out=row)
            return eta
        e = np.broadcast_to(np.asarray(error, float), (self.n_outputs,))
        if np.all(np.isfinite(e)):
            self.beta += eta * np.outer(e, phi)
            np.clip(self.beta, *self.beta_bounds, out=self.beta)
        return eta

    def descent_bound(self, x: Sequence[float], sensitivity: Sequence[float]) -> float:
        r"""The largest rate for which :meth:`descend` lowers a residual: :math:`2/(\|s\|^2\|\bar\phi\|^2)`.

        For a residual :math:`\varepsilon(y)` of the outputs with sensitivity :math:`s=\partial\varepsilon/\partial y`,
        the step :math:`\beta_j \leftarrow \beta_j - \eta\,\varepsilon\,s_j\bar\phi^\top` changes the residual
        (to first order) by :math:`-\eta\,\|s\|^2\|\bar\phi\|^2\varepsilon`: it shrinks iff
        :math:`0<\eta<2/(\|s\|^2\|\bar\phi\|^2)`. The bound is in the residual's own units, so it
        binds when the sensitivity is large, which is where a fixed rate overshoots.
        """
        s = np.asarray(sensitivity, float).reshape(self.n_outputs).tolist()
        return 2.0 / max(self._descent_norm(x, s), 1e-300)

    def normalized_rate(self, x: Sequence[float], sensitivity: Sequence[float], fraction: float) -> float:
        r"""The rate that removes ``fraction`` of a residual at x in one :meth:`descend` step.

        It is :math:`f/(\|s\|^2\|\bar\phi\|^2)`.

        The network's form of a normalised (NLMS) step: the output at x moves by ``fraction`` of the
        first-order correction, as the one-parameter learner's does with ``fraction``/‖s‖².
        """
        s = np.asarray(sensitivity, float).reshape(self.n_outputs).tolist()
        return fraction / max(self._descent_norm(x, s), 1e-300)

    def descend(self, x: Sequence[float], residual: float, sensitivity: Sequence[float], rate: float,
                clip: bool = True) -> float:
        r"""One gradient step on :math:`\tfrac12\varepsilon^2` through the outputs, then the box projection.

        :math:`\beta_j \leftarrow \Pi(\beta_j - \eta\,\varepsilon\,s_j\,\bar\phi^\top)` with the requested
        rate clipped to ``rate_safety`` × :meth:`descent_bound` (``clip=False`` only to show why the
        clip is there). Returns the rate used.
        """
        if not rate >= 0.0:
            raise ParameterError("rate", rate, "a learning rate >= 0")
        phi = self.firing(x)
        s = np.asarray(sensitivity, float).reshape(self.n_outputs)
        eta = float(rate)
        if clip:
            eta = min(eta, self.rate_safety * 2.0 / max(self._descent_norm(x, s.tolist()), 1e-300))
        r = float(residual)
        if math.isfinite(r) and np.all(np.isfinite(s)):
            g = phi if self.groups is None else np.array(self.descent_directions(x))
            self.beta -= eta * r * (np.outer(s, phi) if self.groups is None else s[:, None] * g)
            np.clip(self.beta, *self.beta_bounds, out=self.beta)
        return eta

    def _project(self, beta: np.ndarray) -> np.ndarray:
        return np.clip(beta, *self.beta_bounds)

    def _x(self, x) -> np.ndarray:
        arr = np.asarray(x, dtype=float).reshape(-1)
        if arr.size != self.n_inputs:
            raise ParameterError("x", list(arr), f"{self.n_inputs} inputs")
        return arr

    # --- persistence ----------------------------------------------------------------------
    def copy(self) -> MiFRENN:
        """An independent copy (same antecedents, copied β)."""
        net = copy.copy(self)  # the antecedents are read-only arrays: shared, not rebuilt
        net.centers = list(self.centers)
        net.labels = [list(lab) for lab in self.labels]
        net.beta = self.beta.copy()
        net._cache_key, net._cache_phi = None, np.zeros(0)
        return net

    def save(self, path: str | Path) -> Path:
        """Write the network (antecedents and tuned β) to an ``.npz`` atomically."""
        arrays = {f"center_{i}": c for i, c in enumerate(self.centers)}
        arrays.update(widths=self.widths, beta=self.beta, bounds=np.array(self.beta_bounds),
                      flags=np.array([self.normalize, self.rate_safety, self.n_outputs], float))
        if self.ignores is not None:  # per output, a 0/1 mask of the inputs it ignores
            arrays["ignores"] = np.array([[i in ig for i in range(self.n_inputs)] for ig in self.ignores], float)

        def write(tmp: Path) -> None:
            with open(tmp, "wb") as fh:
                np.savez(fh, **arrays)

        return atomic_write(Path(path), write)

    @classmethod
    def load(cls, path: str | Path) -> MiFRENN:
        """Read a network written by :meth:`save`."""
        try:
            with np.load(Path(path), allow_pickle=False) as z:
                centers = [z[f"center_{i}"] for i in range(sum(k.startswith("center_") for k in z.files))]
                flags = z["flags"]
                ignores = ([np.flatnonzero(row).tolist() for row in z["ignores"]] if "ignores" in z.files
                           else None)
                net = cls(centers, z["widths"], int(flags[2]), normalize=bool(flags[0]),
                          beta_bounds=tuple(z["bounds"]), rate_safety=float(flags[1]), ignores=ignores)
                net.beta = z["beta"].copy()
        except (OSError, KeyError, ValueError) as e:
            raise SofttipError(f"{path}: not a saved MiFRENN ({e})") from None
        return net
