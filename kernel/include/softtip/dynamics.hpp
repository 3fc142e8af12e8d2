// The rigid-body terms a plant evaluation needs, in one forward and one backward pass over the tree:
// the joint-space inertia M (upper triangle, as the Cholesky reads it), the nonlinear effects
// nle = C(q, v) v + g(q), the world joint Jacobians data.J, the placements data.oMi, the spatial
// velocities data.v and the bias accelerations data.a (the classical acceleration at zero q-ddot).
//
// Why not pinocchio::computeAllTerms, which the Python reference calls: it also fills dJ, the
// centroidal map and its derivative (Ag, dAg), the composite-inertia derivatives, the centre of mass
// and the energies, about a third of its cost, and the plant reads none of them. Every quantity
// this pass does fill is computed by the same Pinocchio operations in the same order as in
// computeAllTerms, so the values are bit-identical to the reference (tests/test_kernel.py).
// The energies the log records come from terms_energy() at the logged evaluation only.
#pragma once
#include "pinocchio/algorithm/energy.hpp"
#include "pinocchio/multibody.hpp"
#include "pinocchio/multibody/visitor.hpp"

namespace softtip {

template <typename VQ, typename VV>
struct TermsForward : pinocchio::fusion::JointUnaryVisitorBase<TermsForward<VQ, VV>> {
  using Model = pinocchio::Model;
  using Data = pinocchio::Data;
  typedef boost::fusion::vector<const Model &, Data &, const VQ &, const VV &> ArgsType;

  template <typename JointModel>
  static void algo(const pinocchio::JointModelBase<JointModel> &jmodel,
                   pinocchio::JointDataBase<typename JointModel::JointDataDerived> &jdata, const Model &model,
                   Data &data, const Eigen::MatrixBase<VQ> &q, const Eigen::MatrixBase<VV> &v) {
    using Cols = typename pinocchio::SizeDepType<JointModel::NV>::template ColsReturn<Data::Matrix6x>::Type;
    const auto i = jmodel.id();
    const auto parent = model.parents[i];
    jmodel.calc(jdata.derived(), q.derived(), v.derived());
    // placement and velocity, composed from the parent's (body frame)
    data.liMi[i] = model.jointPlacements[i] * jdata.M();
    data.v[i] = jdata.v();
    if (parent > 0) {
      data.oMi[i] = data.oMi[parent] * data.liMi[i];
      data.v[i] += data.liMi[i].actInv(data.v[parent]);
    } else {
      data.oMi[i] = data.liMi[i];
    }
    // composite inertia seed and the joint's Jacobian columns, both in the world frame
    data.oYcrb[i] = data.oMi[i].act(model.inertias[i]);
    Cols J_cols = jmodel.jointCols(data.J);
    J_cols = data.oMi[i].act(jdata.S());
    // bias accelerations: without gravity (a, for the frame's classical acceleration) and with it
    // (a_gf, for the nonlinear effects)
    data.a_gf[i] = data.a[i] = jdata.c() + (data.v[i] ^ jdata.v());
    if (parent > 0) data.a[i] += data.liMi[i].actInv(data.a[parent]);
    data.a_gf[i] += data.liMi[i].actInv(data.a_gf[parent]);
    // the body's momentum and the force it needs (Newton-Euler)
    data.h[i] = model.inertias[i] * data.v[i];
    data.f[i] = model.inertias[i] * data.a_gf[i] + data.v[i].cross(data.h[i]);
  }
};

struct TermsBackward : pinocchio::fusion::JointUnaryVisitorBase<TermsBackward> {
  using Model = pinocchio::Model;
  using Data = pinocchio::Data;
  typedef boost::fusion::vector<const Model &, Data &> ArgsType;

  template <typename JointModel>
  static void algo(const pinocchio::JointModelBase<JointModel> &jmodel,
                   pinocchio::JointDataBase<typename JointModel::JointDataDerived> &jdata, const Model &model,
                   Data &data) {
    using Cols = typename pinocchio::SizeDepType<JointModel::NV>::template ColsReturn<Data::Matrix6x>::Type;
    const auto i = jmodel.id();
    const auto parent = model.parents[i];
    Cols J_cols = jmodel.jointCols(data.J);
    Cols Ag_cols = jmodel.jointCols(data.Ag);
    // the composite body's momentum per unit joint velocity; M's rows of this joint over its subtree
    pinocchio::motionSet::inertiaAction(data.oYcrb[i], J_cols, Ag_cols);
    data.M.block(jmodel.idx_v(), jmodel.idx_v(), jmodel.nv(), data.nvSubtree[i]).noalias() =
        J_cols.transpose() * data.Ag.middleCols(jmodel.idx_v(), data.nvSubtree[i]);
    jmodel.jointVelocitySelector(data.nle) = jdata.S().transpose() * data.f[i];
    data.oYcrb[parent] += data.oYcrb[i];
    data.f[parent] += data.liMi[i].act(data.f[i]);
  }
};

// M (upper triangle, armature added), nle, J, oMi, v, a at (q, v).
template <typename VQ, typename VV>
inline void dynamics_terms(const pinocchio::Model &model, pinocchio::Data &data, const Eigen::MatrixBase<VQ> &q,
                           const Eigen::MatrixBase<VV> &v) {
  data.v[0].setZero();
  data.a[0].setZero();
  data.a_gf[0] = -model.gravity;
  data.oYcrb[0].setZero();
  data.f[0].setZero();  // the base's share is never read; reset so it does not accumulate
  using Fwd = TermsForward<VQ, VV>;
  for (pinocchio::JointIndex i = 1; i < static_cast<pinocchio::JointIndex>(model.njoints); ++i)
    Fwd::run(model.joints[i], data.joints[i], typename Fwd::ArgsType(model, data, q.derived(), v.derived()));
  for (pinocchio::JointIndex i = static_cast<pinocchio::JointIndex>(model.njoints - 1); i > 0; --i)
    TermsBackward::run(model.joints[i], data.joints[i], TermsBackward::ArgsType(model, data));
  data.M.diagonal() += model.armature;
}

// The kinetic and gravitational energies of the state dynamics_terms last evaluated (Pinocchio's own
// computeMechanicalEnergy, the call computeAllTerms ends with).
inline void terms_energy(const pinocchio::Model &model, pinocchio::Data &data) {
  pinocchio::computeMechanicalEnergy(model, data);
}

}  // namespace softtip
