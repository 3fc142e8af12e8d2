// MiFRENN (Treesatayapun's multi-input fuzzy-rules-emulated network), one MISO output, as a
// Model/Data pair. Mirrors softtip_pin/mifrenn.py (firing, __call__, update); docs/mifrenn.md.
// A redesigned network replaces MiFRENNModel/MiFRENNData and these three functions; the
// controller calls only mifrenn_output and mifrenn_update.
#pragma once
#include <algorithm>
#include <cmath>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "softtip/contact.hpp"

namespace softtip {

struct MiFRENNModel {
  std::vector<int> sizes;        // sets per input
  Eigen::VectorXd c_all, inv_s;  // all centres, 1/sigma repeated per set
  bool normalize = true;
  double beta_lo = -10.0, beta_hi = 10.0, rate_safety = 0.5;
  int n_rules = 0;
  int n_outputs = 1;  // MISO networks sharing their antecedents: beta is n_outputs x n_rules (row-major)
  // MiFRENN.groups: per output, each rule's group on the inputs the output reads (n_outputs x n_rules,
  // row-major); empty: every output reads every input. n_groups: per output, 1 + its largest group.
  std::vector<int> groups, n_groups;
};

struct MiFRENNData {
  Eigen::VectorXd beta, phi, mu, d, x_cache, tmp;
  Eigen::VectorXd g, acc;  // the descent directions (n_outputs x n_rules) and a group sum's scratch
  bool cached = false;
  explicit MiFRENNData(const MiFRENNModel &m, const Eigen::VectorXd &beta0)
      : beta(beta0), phi(m.n_rules), mu(m.c_all.size()), d(m.c_all.size()), x_cache(m.sizes.size()), tmp(m.n_rules),
        g(m.groups.empty() ? 0 : m.n_outputs * m.n_rules), acc(m.groups.empty() ? 0 : m.n_rules) {}
  // beta(j, k): output j, rule k
  MiFRENNData() = default;
};

// numpy's float64 add.reduce: the first element, plus the pairwise sum of the rest (8 accumulators).
// a[0] + a[1] + ... in index order (mifrenn.py's _sum; numpy's pairwise order differs between versions)
inline double seq_sum(const double *a, long n) {
  double s = 0.0;
  for (long i = 0; i < n; ++i) s += a[i];
  return s;
}

inline double end_set(double z) { return std::min(1.0, 2.0 / (1.0 + std::exp(std::min(700.0, z)))); }

// Rule firing strengths phi(x) (normalised if the network is); cached for the last input.
inline const Eigen::VectorXd &mifrenn_firing(const MiFRENNModel &m, MiFRENNData &d, const double *x) {
  const int ni = static_cast<int>(m.sizes.size());
  if (d.cached) {
    bool same = true;
    for (int i = 0; i < ni; ++i) same = same && d.x_cache[i] == x[i];
    if (same) return d.phi;
  }
  int k = 0;
  for (int i = 0; i < ni; ++i)
    for (int j = 0; j < m.sizes[i]; ++j, ++k) d.d[k] = (x[i] - m.c_all[k]) * m.inv_s[k];
  // Gaussian sets inside, sigmoid-shouldered sets at both ends (MiFRENN._mu)
  k = 0;
  for (int i = 0; i < ni; ++i) {
    const int i0 = k, i1 = k + m.sizes[i] - 1;
    for (int j = i0 + 1; j < i1; ++j) d.mu[j] = std::exp(-0.5 * d.d[j] * d.d[j]);
    d.mu[i0] = end_set(2.0 * d.d[i0]);
    d.mu[i1] = end_set(-2.0 * d.d[i1]);
    k += m.sizes[i];
  }
  // product over inputs, the last input fastest (itertools.product order)
  int len = m.sizes[0];
  for (int j = 0; j < len; ++j) d.phi[j] = d.mu[j];
  int off = m.sizes[0];
  for (int i = 1; i < ni; ++i) {
    const int K = m.sizes[i];
    for (int a = len - 1; a >= 0; --a) {
      const double pa = d.phi[a];
      for (int b = K - 1; b >= 0; --b) d.tmp[a * K + b] = pa * d.mu[off + b];
    }
    len *= K;
    for (int j = 0; j < len; ++j) d.phi[j] = d.tmp[j];
    off += K;
  }
  if (m.normalize) {
    const double total = seq_sum(d.phi.data(), m.n_rules);
    if (total > 1e-300)
      for (int j = 0; j < m.n_rules; ++j) d.phi[j] = d.phi[j] / total;
    else
      d.phi.setConstant(1.0 / m.n_rules);
  }
  for (int i = 0; i < ni; ++i) d.x_cache[i] = x[i];
  d.cached = true;
  return d.phi;
}

// a . b in index order without fused multiply-adds (mifrenn.py's _dot): the network's sums do not
// go through numpy's BLAS, whose kernels (and rounding) depend on the CPU
inline double seq_dot(const double *a, const double *b, long n) {
  double s = a[0] * b[0];
  for (long i = 1; i < n; ++i) s += a[i] * b[i];
  return s;
}

// y = beta phi(x) (MiFRENN.__call__): one dot product per output
inline void mifrenn_outputs(const MiFRENNModel &m, MiFRENNData &d, const double *x, double *y) {
  const Eigen::VectorXd &phi = mifrenn_firing(m, d, x);
  for (int j = 0; j < m.n_outputs; ++j) y[j] = seq_dot(d.beta.data() + j * m.n_rules, phi.data(), m.n_rules);
}

// MiFRENN.descent_directions (with groups): per output, the firing summed over the ignored inputs' sets,
// a running sum per group in rule order, into d.g (row-major)
inline void mifrenn_directions(const MiFRENNModel &m, MiFRENNData &d) {
  for (int j = 0; j < m.n_outputs; ++j) {
    const int *grp = m.groups.data() + j * m.n_rules;
    for (int k = 0; k < m.n_groups[j]; ++k) d.acc[k] = 0.0;
    for (int r = 0; r < m.n_rules; ++r) d.acc[grp[r]] += d.phi[r];
    for (int r = 0; r < m.n_rules; ++r) d.g[j * m.n_rules + r] = d.acc[grp[r]];
  }
}

// MiFRENN._descent_norm: |s|^2 |phi|^2, or with groups sum_j s_j^2 (g_j . phi) (in index order)
inline double mifrenn_descent_norm(const MiFRENNModel &m, MiFRENNData &d, const double *s) {
  const Eigen::VectorXd &phi = d.phi;
  if (m.groups.empty()) return seq_dot(s, s, m.n_outputs) * seq_dot(phi.data(), phi.data(), m.n_rules);
  mifrenn_directions(m, d);
  double total = 0.0;
  for (int j = 0; j < m.n_outputs; ++j)
    total += s[j] * s[j] * seq_dot(d.g.data() + j * m.n_rules, phi.data(), m.n_rules);
  return total;
}

// MiFRENN.normalized_rate: fraction / (|s|^2 |phi|^2), the rate that removes that fraction of a residual at x.
inline double mifrenn_normalized_rate(const MiFRENNModel &m, MiFRENNData &d, const double *x, const double *s,
                                      double fraction) {
  mifrenn_firing(m, d, x);
  return fraction / std::max(mifrenn_descent_norm(m, d, s), 1e-300);
}

// MiFRENN.descend: beta_j <- clip(beta_j - eta r s_j phi), eta = min(rate, safety 2 / (|s|^2 |phi|^2)); with
// groups, phi replaced by each output's marginal firing g_j and the bound by safety 2 / sum_j s_j^2 (g_j . phi).
inline double mifrenn_descend(const MiFRENNModel &m, MiFRENNData &d, const double *x, double residual,
                              const double *s, double rate, bool clip) {
  const Eigen::VectorXd &phi = mifrenn_firing(m, d, x);
  double eta = rate;
  if (clip) eta = std::min(eta, m.rate_safety * 2.0 / std::max(mifrenn_descent_norm(m, d, s), 1e-300));
  bool finite = std::isfinite(residual);
  for (int j = 0; j < m.n_outputs; ++j) finite = finite && std::isfinite(s[j]);
  if (finite) {
    const bool grouped = !m.groups.empty();
    if (grouped) mifrenn_directions(m, d);
    const double k = eta * residual;
    for (int j = 0; j < m.n_outputs; ++j)
      for (int r = 0; r < m.n_rules; ++r) {
        double &b = d.beta[j * m.n_rules + r];
        const double dir = grouped ? d.g[j * m.n_rules + r] : phi[r];
        b = std::min(std::max(b - k * (s[j] * dir), m.beta_lo), m.beta_hi);
      }
  }
  return eta;
}

}  // namespace softtip
