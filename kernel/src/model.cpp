// The robot model crossing (softtip_pin/model.py's Arm.model). A pin.Model in Python is a Boost.Python
// wrapper around the very pinocchio::Model of the pin wheel's libpinocchio, the library this extension
// links: its address is asked from Boost.Python's converter registry and the model copied as it is (no
// serialization, every field and joint type exact). model_fields reads the copy back for the tests.
#include <string>

#include <boost/mpl/for_each.hpp>
#include <boost/mpl/identity.hpp>
#include <boost/mpl/placeholders.hpp>
#include <boost/python/converter/from_python.hpp>
#include <boost/python/converter/registered.hpp>

#include <nanobind/eigen/dense.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include "expose.hpp"
#include "objects.hpp"

namespace softtip::python {

using namespace nb::literals;

const pinocchio::Model &robot_model(nb::handle model) {
  namespace cv = boost::python::converter;
  void *p = cv::get_lvalue_from_python(model.ptr(), cv::registered<pinocchio::Model>::converters);
  if (!p) {
    PyErr_Clear();
    throw nb::type_error("expected a pinocchio.Model (the arm's model)");
  }
  return *static_cast<const pinocchio::Model *>(p);
}

// The shortnames of the joints the kernel was compiled for (kernel_joint in softtip/dynamics.hpp).
std::vector<std::string> kernel_joints() {
  std::vector<std::string> out;
  boost::mpl::for_each<pinocchio::JointModelVariant::types, boost::mpl::make_identity<boost::mpl::_1>>(
      [&out](auto tag) {
        using J = typename decltype(tag)::type;
        if constexpr (kernel_joint<J>) out.push_back(J::classname());
      });
  return out;
}

std::string unsupported_joint(const pinocchio::Model &model) {
  for (pinocchio::JointIndex i = 1; i < model.joints.size(); ++i)
    if (!kernel_supports(model.joints[i])) {
      std::string names;
      for (const auto &n : kernel_joints()) names += (names.empty() ? "" : ", ") + n;
      return "joint '" + model.names[i] + "' is a " + model.joints[i].shortname() +
             ", which the compiled kernel was not built for (it runs " + names +
#ifndef SOFTTIP_ALL_JOINTS
             "; -Ccmake.define.SOFTTIP_ALL_JOINTS=ON adds every other joint but composite and mimic" +
#endif
             ")";
    }
  return "";
}

namespace {

Eigen::Matrix4d homogeneous(const pinocchio::SE3 &M) { return M.toHomogeneousMatrix(); }

nb::dict inertia(const pinocchio::Inertia &I) {
  nb::dict d;
  d["mass"] = I.mass();
  d["lever"] = Eigen::Vector3d(I.lever());
  d["inertia"] = Eigen::Matrix3d(I.inertia().matrix());
  return d;
}

// The kernel's copy of the model, field by field (tests/test_kernel.py compares it with the pin.Model).
nb::dict model_fields(const Plant &plant) {
  const pinocchio::Model &m = plant.m.model;
  nb::dict out;
  out["name"] = m.name;
  out["nq"] = m.nq;
  out["nv"] = m.nv;
  out["nvExtended"] = m.nvExtended;
  out["njoints"] = m.njoints;
  out["nbodies"] = m.nbodies;
  out["nframes"] = m.nframes;
  out["names"] = m.names;
  out["parents"] = std::vector<long>(m.parents.begin(), m.parents.end());
  out["idx_qs"] = m.idx_qs;
  out["nqs"] = m.nqs;
  out["idx_vs"] = m.idx_vs;
  out["nvs"] = m.nvs;
  nb::list joints, placements, inertias, frames;
  for (pinocchio::JointIndex i = 0; i < m.joints.size(); ++i) {
    joints.append(i ? m.joints[i].shortname() : std::string());  // the universe's joint has no type
    placements.append(homogeneous(m.jointPlacements[i]));
    inertias.append(inertia(m.inertias[i]));
  }
  out["joints"] = joints;
  out["jointPlacements"] = placements;
  out["inertias"] = inertias;
  for (const auto &f : m.frames) {
    nb::dict d;
    d["name"] = f.name;
    d["type"] = static_cast<int>(f.type);
    d["parentJoint"] = static_cast<long>(f.parentJoint);
    d["parentFrame"] = static_cast<long>(f.parentFrame);
    d["placement"] = homogeneous(f.placement);
    d["inertia"] = inertia(f.inertia);
    frames.append(d);
  }
  out["frames"] = frames;
  using V = Eigen::VectorXd;
  out["lowerPositionLimit"] = V(m.lowerPositionLimit);
  out["upperPositionLimit"] = V(m.upperPositionLimit);
  out["positionLimitMargin"] = V(m.positionLimitMargin);
  out["lowerVelocityLimit"] = V(m.lowerVelocityLimit);
  out["upperVelocityLimit"] = V(m.upperVelocityLimit);
  out["lowerEffortLimit"] = V(m.lowerEffortLimit);
  out["upperEffortLimit"] = V(m.upperEffortLimit);
  out["lowerDryFrictionLimit"] = V(m.lowerDryFrictionLimit);
  out["upperDryFrictionLimit"] = V(m.upperDryFrictionLimit);
  out["damping"] = V(m.damping);
  out["armature"] = V(m.armature);
  out["rotorInertia"] = V(m.rotorInertia);
  out["rotorGearRatio"] = V(m.rotorGearRatio);
  out["gravity"] = Eigen::Matrix<double, 6, 1>(m.gravity.toVector());
  return out;
}

}  // namespace

void expose_model(nb::module_ &m) {
  m.attr("PINOCCHIO_VERSION") = SOFTTIP_PINOCCHIO_VERSION;  // built against (softtip_pin/kernel.py checks it)
  m.attr("KERNEL_JOINTS") = nb::tuple(nb::cast(kernel_joints()));  // what make_plant accepts
  m.def("unsupported_joint", [](nb::handle model) { return unsupported_joint(robot_model(model)); }, "model"_a,
        "Why the kernel cannot run this pin.Model ('' when it can).");
  m.def("model_fields", &model_fields, "plant"_a);
}

}  // namespace softtip::python
