// What the binding files share: the Python objects Plant and Controller (a model and its data, as
// everywhere in the kernel), the array types they accept, and the robot model crossing (model.cpp).
#pragma once
#include <memory>
#include <string>

#include <nanobind/eigen/dense.h>
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>

#include "softtip/controllers.hpp"
#include "softtip/loop.hpp"
#include "softtip/plant.hpp"

namespace softtip::python {

namespace nb = nanobind;

using Arr1 = nb::ndarray<const double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using Arr2 = nb::ndarray<const double, nb::ndim<2>, nb::c_contig, nb::device::cpu>;

inline Vec3 vec3(const Arr1 &a) {
  if (a.shape(0) != 3) throw nb::value_error("expected a 3-vector");
  return Vec3(a(0), a(1), a(2));
}

// How a loop ended (loop.hpp's Result), under the keys kernel.py reads: simulate.cpp's run, batch.cpp's run_batch.
inline void put_result(nb::dict &out, const Result &r) {
  out["status"] = r.status;
  out["k"] = r.k;
  out["n_logged"] = r.n_logged;
  out["extra_pieces"] = r.extra_pieces;
  out["p"] = r.p;
  out["cos_theta"] = r.cos_theta;
  out["in_contact"] = r.in_contact;
  out["q"] = r.q;
  out["v"] = r.v;
}

struct Plant {
  PlantModel m;
  std::unique_ptr<PlantData> d;
};

struct Controller {
  ControllerModel m;
  std::unique_ptr<ControllerData> d;
  nb::object plant_ref;  // keeps the plant (its model) alive
};

// The robot model crossing (model.cpp): the pinocchio::Model behind a pin.Model, and why the kernel
// cannot run it ("" when it can).
const pinocchio::Model &robot_model(nb::handle model);
std::string unsupported_joint(const pinocchio::Model &model);

}  // namespace softtip::python
