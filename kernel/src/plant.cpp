// The plant's binding (softtip_pin/plant.py): make_plant builds the kernel's PlantModel from the Python
// Plant's numbers and the robot model (model.cpp); Plant.evaluate, rigid_terms, frame_jacobian,
// project_to_rolling for the tests; assign, a live session's change of the plant. Plant.floor_us_per_step is bound with the loop (simulate.cpp). The one file that
// compiles the plant's evaluation and the dynamics passes (the explicit instantiations below).
#include <string>
#include <vector>

#include <nanobind/eigen/dense.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/unique_ptr.h>
#include <nanobind/stl/vector.h>

#include "expose.hpp"
#include "objects.hpp"

// The plant's heavy functions, compiled here only (the extern templates of softtip/plant.hpp).
namespace softtip {
template void dynamics_terms<VecX, VecX>(const pinocchio::Model &, pinocchio::Data &, const Eigen::MatrixBase<VecX> &,
                                         const Eigen::MatrixBase<VecX> &);
template void frame_jacobian<VecX, Mat6X>(const pinocchio::Model &, pinocchio::Data &, const Eigen::MatrixBase<VecX> &,
                                          pinocchio::FrameIndex, Mat6X &);
template const PlantState &evaluate<VecX, VecX, VecX>(const PlantModel &, PlantData &, const VecX &, const VecX &,
                                                      const VecX &, int, const Vec2 &, bool);
template void project_to_rolling<VecX>(const PlantModel &, PlantData &, const VecX &, VecX &);
template void contact_directions<VecX>(const PlantModel &, pinocchio::Data &, Mat6X &, Mat2X &, PlantState &,
                                       const VecX &, VecX &, VecX &);
}  // namespace softtip

namespace softtip::python {

using namespace nb::literals;

namespace {

std::unique_ptr<Plant> make_plant(nb::handle model, long fid, Arr1 axis, Arr1 n, Arr1 s0, Arr1 bend, Arr2 T, Arr2 TNx,
                                  std::vector<int> rows, double c0, double E, double xi, double mu, double r,
                                  double drift_gain, double stick_velocity, int law, int surface_kind, Arr1 center,
                                  Arr1 surface_axis, double radius, bool inside) {
  const pinocchio::Model &source = robot_model(model);
  const std::string why = unsupported_joint(source);
  if (!why.empty()) throw nb::value_error(why.c_str());
  auto p = std::make_unique<Plant>();
  PlantModel &m = p->m;
  m.model = source;
  if (fid < 0 || fid >= static_cast<long>(m.model.nframes)) throw nb::value_error("tip frame index out of range");
  m.fid = static_cast<pinocchio::FrameIndex>(fid);
  m.nq = m.model.nq;
  m.nv = m.model.nv;
  m.vector_space = m.nq == m.nv;
  m.axis_local = vec3(axis);
  m.n = vec3(n);
  m.s0 = vec3(s0);
  m.bend = vec3(bend);
  if (T.shape(0) != 2 || T.shape(1) != 3 || TNx.shape(0) != 2 || TNx.shape(1) != 3)
    throw nb::value_error("T and TNx must be 2x3");
  for (int i = 0; i < 2; ++i)
    for (int j = 0; j < 3; ++j) {
      m.T(i, j) = T(i, j);
      m.TNx(i, j) = TNx(i, j);
    }
  if (rows.empty() || rows.size() > 2) throw nb::value_error("one or two rolling rows");
  m.rows = rows;
  m.c0 = c0;
  m.E = E;
  m.xi = xi;
  m.mu = mu;
  m.r = r;
  m.drift_gain = drift_gain;
  m.stick_velocity = stick_velocity;
  m.law = law == 0 ? Law::seed : Law::energy;
  // the surface's shape (surface.hpp): 0 plane (n, s0, T, TNx above), 1 sphere, 2 cylinder
  if (surface_kind < 0 || surface_kind > 2) throw nb::value_error("surface kind is 0 (plane), 1 or 2");
  m.surf.kind = static_cast<SurfaceKind>(surface_kind);
  m.surf.center = vec3(center);
  m.surf.axis = vec3(surface_axis);
  m.surf.ref_normal = m.n;
  m.surf.ref_point = m.s0;
  m.surf.radius = radius;
  m.surf.inside = inside;
  m.curved = m.surf.kind != SurfaceKind::plane;
  if (m.curved && !(radius > 0.0)) throw nb::value_error("a curved surface needs a radius > 0");
  p->d = std::make_unique<PlantData>(m);
  return p;
}

nb::dict state_dict(const PlantState &s) {
  nb::dict out;
  out["qdd"] = VecX(s.qdd);
  out["lam"] = Eigen::Vector2d(s.lam);
  out["v_slip"] = Eigen::Vector2d(s.v_slip);
  out["t_law"] = Eigen::Vector2d(s.t_law);
  out["t_total"] = Eigen::Vector2d(s.t_total);
  out["o4"] = Eigen::Vector3d(s.o4);
  out["u"] = Eigen::Vector3d(s.u);
  out["p"] = s.p;
  out["cos_theta"] = s.cos_theta;
  out["f_c"] = s.f_c;
  out["normal"] = s.normal;
  out["mode"] = s.mode;
  out["n"] = Eigen::Vector3d(s.n);
  out["T"] = Eigen::MatrixXd(s.T);
  return out;
}

}  // namespace

void expose_plant(nb::module_ &m) {
  nb::class_<Plant>(m, "Plant")
      .def_prop_ro("nq", [](const Plant &p) { return p.m.nq; })
      .def_prop_ro("nv", [](const Plant &p) { return p.m.nv; })
      .def("evaluate",
           [](Plant &p, const VecX &q, const VecX &v, const VecX &tau, int mode, const Eigen::Vector2d &slip_dir,
              bool has_slip_dir) {
             return state_dict(evaluate(p.m, *p.d, q, v, tau, mode, slip_dir, has_slip_dir));
           },
           "q"_a, "v"_a, "tau"_a, "mode"_a, "slip_dir"_a, "has_slip_dir"_a = true)
      .def("rigid_terms",  // dynamics_terms and the energies, for tests against computeAllTerms
           [](Plant &p, const VecX &q, const VecX &v) {
             auto &d = p.d->data;
             dynamics_terms(p.m.model, d, q, v);
             terms_energy(p.m.model, d);
             Eigen::MatrixXd M = d.M.triangularView<Eigen::Upper>();
             Eigen::MatrixXd J = d.J;
             return nb::make_tuple(M, VecX(d.nle), J, d.kinetic_energy, d.potential_energy);
           },
           "q"_a, "v"_a)
      .def("frame_jacobian",  // frame_jacobian, for tests against computeFrameJacobian (LOCAL_WORLD_ALIGNED)
           [](Plant &p, const VecX &q) {
             Mat6X J = Mat6X::Zero(6, p.m.nv);
             frame_jacobian(p.m.model, p.d->data, q, p.m.fid, J);
             return nb::make_tuple(Eigen::MatrixXd(J), Eigen::Matrix4d(p.d->data.oMf[p.m.fid].toHomogeneousMatrix()));
           },
           "q"_a)
      .def("assign",  // take another plant's model (a live change of E or of the surface); data rebuilt
           [](Plant &p, const Plant &other) {
             if (other.m.nq != p.m.nq || other.m.nv != p.m.nv || other.m.fid != p.m.fid)
               throw nb::value_error("assign: the other plant is of another robot or tip frame");
             p.m = other.m;  // the address of p.m stays: a compiled controller built on p keeps pointing at it
             p.d = std::make_unique<PlantData>(p.m);
           },
           "other"_a)
      .def("project_to_rolling",
           [](Plant &p, const VecX &q, const VecX &v) {
             VecX out = v;
             project_to_rolling(p.m, *p.d, q, out);
             return out;
           })
      // True while the copy is the pin.Model field for field (pinocchio::Model::operator==): the Python side
      // rebuilds the plant when the arm's model was changed since (gravity, an inertia, a limit...)
      .def("same_model", [](const Plant &p, nb::handle model) { return p.m.model == robot_model(model); },
           "model"_a);
  m.def("make_plant", &make_plant);
}

}  // namespace softtip::python
