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
//
// Compiled once, in src/plant.cpp (the extern template below): the passes are the kernel's costliest
// code to compile, one instantiation a joint type.
#pragma once
#include <stdexcept>
#include <tuple>
#include <type_traits>

#include "pinocchio/algorithm/energy.hpp"
#include "pinocchio/multibody.hpp"

namespace softtip {

// The joints the passes are compiled for. By default those a URDF makes (Pinocchio's parser: revolute,
// aligned or not, continuous, prismatic, floating, planar). With SOFTTIP_ALL_JOINTS (CMake option of
// the same name) also spherical, ZYX, translation, ellipsoid, helical and universal: ~8 s more of
// CPU to build. Never the composite and the mimic joint: each holds any joint of the collection, so
// the passes for it compile the whole collection again (~16 s apiece). make_plant refuses a model
// with another joint (unsupported_joint names it), and simulate() runs it on the Python backend.
template <typename JointModel, typename... Joints>
inline constexpr bool one_of = (std::is_same_v<JointModel, Joints> || ...);

template <typename JointModel>
inline constexpr bool kernel_joint =
    one_of<JointModel, pinocchio::JointModelRX, pinocchio::JointModelRY, pinocchio::JointModelRZ,
           pinocchio::JointModelRevoluteUnaligned, pinocchio::JointModelRUBX, pinocchio::JointModelRUBY,
           pinocchio::JointModelRUBZ, pinocchio::JointModelRevoluteUnboundedUnaligned, pinocchio::JointModelPX,
           pinocchio::JointModelPY, pinocchio::JointModelPZ, pinocchio::JointModelPrismaticUnaligned,
           pinocchio::JointModelFreeFlyer, pinocchio::JointModelPlanar>
#ifdef SOFTTIP_ALL_JOINTS
    || one_of<JointModel, pinocchio::JointModelSpherical, pinocchio::JointModelSphericalZYX,
              pinocchio::JointModelTranslation, pinocchio::JointModelEllipsoid, pinocchio::JointModelHX,
              pinocchio::JointModelHY, pinocchio::JointModelHZ, pinocchio::JointModelHelicalUnaligned,
              pinocchio::JointModelUniversal>
#endif
    ;

inline bool kernel_supports(const pinocchio::JointModel &jmodel) {
  return boost::apply_visitor([](const auto &j) { return kernel_joint<std::decay_t<decltype(j)>>; }, jmodel);
}

// Algo::algo(jmodel, jdata, args...) on the joint's own type: the dispatch of Pinocchio's
// JointUnaryVisitorBase::run (one switch on the model's variant, then the data of the same type),
// instantiated for the kernel's joints only.
template <typename Algo, typename... Args>
struct KernelJointVisitor : boost::static_visitor<void> {
  pinocchio::JointData &jdata;
  std::tuple<Args &...> args;
  KernelJointVisitor(pinocchio::JointData &jd, Args &...a) : jdata(jd), args(a...) {}
  template <typename JointModel>
  void operator()(const JointModel &jmodel) const {
    if constexpr (kernel_joint<JointModel>) {
      auto &jd = boost::get<typename JointModel::JointDataDerived>(jdata);
      std::apply([&](Args &...a) { Algo::algo(jmodel, jd, a...); }, args);
    } else {
      throw std::logic_error("softtip kernel: a joint it was not compiled for reached the dynamics pass");
    }
  }
};

template <typename Algo, typename... Args>
inline void visit_joint(const pinocchio::JointModel &jmodel, pinocchio::JointData &jdata, Args &...args) {
  boost::apply_visitor(KernelJointVisitor<Algo, Args...>(jdata, args...), jmodel);
}

template <typename VQ, typename VV>
struct TermsForward {
  using Model = pinocchio::Model;
  using Data = pinocchio::Data;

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

struct TermsBackward {
  using Model = pinocchio::Model;
  using Data = pinocchio::Data;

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
void dynamics_terms(const pinocchio::Model &model, pinocchio::Data &data, const Eigen::MatrixBase<VQ> &q,
                    const Eigen::MatrixBase<VV> &v) {
  data.v[0].setZero();
  data.a[0].setZero();
  data.a_gf[0] = -model.gravity;
  data.oYcrb[0].setZero();
  data.f[0].setZero();  // the base's share is never read; reset so it does not accumulate
  using Fwd = TermsForward<VQ, VV>;
  for (pinocchio::JointIndex i = 1; i < static_cast<pinocchio::JointIndex>(model.njoints); ++i)
    visit_joint<Fwd>(model.joints[i], data.joints[i], model, data, q.derived(), v.derived());
  for (pinocchio::JointIndex i = static_cast<pinocchio::JointIndex>(model.njoints - 1); i > 0; --i)
    visit_joint<TermsBackward>(model.joints[i], data.joints[i], model, data);
  data.M.diagonal() += model.armature;
}

extern template void dynamics_terms<Eigen::VectorXd, Eigen::VectorXd>(const pinocchio::Model &, pinocchio::Data &,
                                                                      const Eigen::MatrixBase<Eigen::VectorXd> &,
                                                                      const Eigen::MatrixBase<Eigen::VectorXd> &);

// Pinocchio's computeFrameJacobian(model, data, q, fid, LOCAL_WORLD_ALIGNED, J) for the kernel's joints:
// the same two passes over the frame's support with the same operations (the placements, data.oMf[fid],
// then J's columns of the support; the other columns are left as they are). Pinocchio's own is an
// inline template whose passes cover every joint type, composite and mimic included: about 19 s of
// compile in each file that calls it.
struct FrameKinematics {
  template <typename JointModel, typename VQ>
  static void algo(const pinocchio::JointModelBase<JointModel> &jmodel,
                   pinocchio::JointDataBase<typename JointModel::JointDataDerived> &jdata, const pinocchio::Model &model,
                   pinocchio::Data &data, const Eigen::MatrixBase<VQ> &q) {
    const auto i = jmodel.id();
    const auto parent = model.parents[i];
    jmodel.calc(jdata.derived(), q.derived());
    data.liMi[i] = model.jointPlacements[i] * jdata.M();
    if (parent > 0)
      data.oMi[i] = data.oMi[parent] * data.liMi[i];
    else
      data.oMi[i] = data.liMi[i];
  }
};

struct FrameJacobianColumns {
  template <typename JointModel, typename MJ>
  static void algo(const pinocchio::JointModelBase<JointModel> &jmodel,
                   pinocchio::JointDataBase<typename JointModel::JointDataDerived> &jdata, const pinocchio::Data &data,
                   const pinocchio::SE3 &oMf, MJ &J) {
    auto placement = data.oMi[jmodel.id()];
    placement.translation().noalias() -= oMf.translation();
    jmodel.jointCols(J) = placement.act(jdata.S());
  }
};

template <typename VQ, typename MJ>
void frame_jacobian(const pinocchio::Model &model, pinocchio::Data &data, const Eigen::MatrixBase<VQ> &q,
                    pinocchio::FrameIndex fid, MJ &J) {
  const auto &frame = model.frames[fid];
  const auto &support = model.supports[frame.parentJoint];
  for (size_t k = 1; k < support.size(); ++k)
    visit_joint<FrameKinematics>(model.joints[support[k]], data.joints[support[k]], model, data, q.derived());
  auto &oMf = data.oMf[fid];
  oMf = data.oMi[frame.parentJoint] * frame.placement;
  const pinocchio::SE3 &oMf_c = oMf;
  const pinocchio::Data &data_c = data;
  for (size_t k = 1; k < support.size(); ++k)
    visit_joint<FrameJacobianColumns>(model.joints[support[k]], data.joints[support[k]], data_c, oMf_c, J);
}

extern template void frame_jacobian<Eigen::VectorXd, Eigen::Matrix<double, 6, Eigen::Dynamic>>(
    const pinocchio::Model &, pinocchio::Data &, const Eigen::MatrixBase<Eigen::VectorXd> &, pinocchio::FrameIndex,
    Eigen::Matrix<double, 6, Eigen::Dynamic> &);

// The kinetic and gravitational energies of the state dynamics_terms last evaluated (Pinocchio's own
// computeMechanicalEnergy, the call computeAllTerms ends with).
inline void terms_energy(const pinocchio::Model &model, pinocchio::Data &data) {
  pinocchio::computeMechanicalEnergy(model, data);
}

}  // namespace softtip
