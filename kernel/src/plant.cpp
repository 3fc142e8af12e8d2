// The plant's binding (softtip_pin/plant.py): make_plant builds the kernel's PlantModel from the Python
// Plant's numbers and the robot model (model.cpp); Plant.evaluate, rigid_terms, frame_jacobian,
// project_to_rolling for the tests; assign, a live session's change of the plant. Plant.floor_us_per_step is bound with the loop (simulate.cpp). The one file that
// compiles the plant's evaluation and the dynamics passes (the explicit instantiations below).
#include <string>
#include <vector>

#include <nanobind/eigen/dense.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/unique_ptr.h>
#include <nanobind/stl/optional.h>
#include <nanobind/stl/vector.h>
#include <nanobind/ndarray.h>
#include <optional>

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

template <typename T>
std::vector<T> flat(nb::handle h, size_t cols, size_t rows_expected, const char *what) {
  auto a = nb::cast<nb::ndarray<const T, nb::c_contig, nb::device::cpu>>(h);
  const size_t rows = a.ndim() >= 1 ? a.shape(0) : 0;
  size_t total = 1;
  for (size_t i = 0; i < a.ndim(); ++i) total *= a.shape(i);
  if (total != rows * cols || (rows_expected && rows != rows_expected))
    throw nb::value_error((std::string("mesh array ") + what + " has the wrong shape").c_str());
  return std::vector<T>(a.data(), a.data() + total);
}

// (V, F, face normals, edge normals, vertex normals, neighbours) -> the MeshModel and coal's tree, built as
// mesh_surface.py builds its own (beginModel, addVertices, addTriangles, endModel: the same tree)
std::shared_ptr<const MeshModel> build_mesh(const nb::tuple &t) {
  if (t.size() != 6) throw nb::value_error("a mesh is (V, F, fn, en, vn, nb)");
  auto mm = std::make_shared<MeshModel>();
  mm->V = flat<double>(t[0], 3, 0, "V");
  mm->F = flat<long>(t[1], 3, 0, "F");
  const size_t nv = mm->V.size() / 3, nf = mm->F.size() / 3;
  mm->fn = flat<double>(t[2], 3, nf, "fn");
  mm->en = flat<double>(t[3], 9, nf, "en");
  mm->vn = flat<double>(t[4], 3, nv, "vn");
  mm->nb = flat<long>(t[5], 3, nf, "nb");
  for (long k : mm->F)
    if (k < 0 || static_cast<size_t>(k) >= nv) throw nb::value_error("a mesh face indexes no vertex");
  for (long k : mm->nb)
    if (k < -1 || k >= static_cast<long>(nf)) throw nb::value_error("a mesh neighbour indexes no face");
  coal::MatrixX3s P(nv, 3);
  for (size_t i = 0; i < nv; ++i)
    for (int j = 0; j < 3; ++j) P(i, j) = mm->V[3 * i + j];
  coal::Matrixx3i T(nf, 3);
  for (size_t i = 0; i < nf; ++i)
    for (int j = 0; j < 3; ++j) T(i, j) = mm->F[3 * i + j];
  mm->bvh = std::make_shared<coal::BVHModel<coal::OBBRSS>>();
  mm->bvh->beginModel(static_cast<unsigned>(nf), static_cast<unsigned>(nv));
  mm->bvh->addVertices(P);
  mm->bvh->addTriangles(T);
  mm->bvh->endModel();
  mm->id = next_mesh_id();
  return mm;
}

std::unique_ptr<Plant> make_plant(nb::handle model, long fid, Arr1 axis, Arr1 n, Arr1 s0, Arr1 bend, Arr2 T, Arr2 TNx,
                                  std::vector<int> rows, double c0, double E, double xi, double mu, double r,
                                  double drift_gain, double stick_velocity, int law, int surface_kind, Arr1 center,
                                  Arr1 surface_axis, double radius, bool inside, std::optional<nb::tuple> mesh_arrays) {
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
  if (surface_kind < 0 || surface_kind > 3) throw nb::value_error("surface kind is 0 (plane), 1, 2 or 3 (mesh)");
  m.surf.kind = static_cast<SurfaceKind>(surface_kind);
  m.surf.center = vec3(center);
  m.surf.axis = vec3(surface_axis);
  m.surf.ref_normal = m.n;
  m.surf.ref_point = m.s0;
  m.surf.radius = radius;
  m.surf.inside = inside;
  m.curved = m.surf.kind != SurfaceKind::plane;
  if (m.curved && m.surf.kind != SurfaceKind::mesh && !(radius > 0.0))
    throw nb::value_error("a curved surface needs a radius > 0");
  if (m.surf.kind == SurfaceKind::mesh) {  // the triangles and their normals (mesh_surface.py), the tree built here
    if (!mesh_arrays) throw nb::value_error("a mesh surface needs its arrays");
    m.surf.mesh = build_mesh(*mesh_arrays);
  }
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
  m.def("make_plant", &make_plant, "model"_a, "fid"_a, "axis"_a, "n"_a, "s0"_a, "bend"_a, "T"_a, "TNx"_a, "rows"_a,
        "c0"_a, "E"_a, "xi"_a, "mu"_a, "r"_a, "drift_gain"_a, "stick_velocity"_a, "law"_a, "surface_kind"_a,
        "center"_a, "surface_axis"_a, "radius"_a, "inside"_a, "mesh_arrays"_a = nb::none());
  // the mesh surface's phi, n, H at points (tests against mesh_surface.py)
  m.def("mesh_local", [](const Plant &p, const Eigen::Vector3d &x) {
    if (p.m.surf.kind != SurfaceKind::mesh) throw nb::value_error("not a mesh surface");
    SurfaceLocal l;
    mesh_local(*p.m.surf.mesh, x, l);
    Eigen::Matrix3d H;
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) H(i, j) = l.H[i][j];
    return nb::make_tuple(l.phi, Eigen::Vector3d(l.n), H);
  });
}

}  // namespace softtip::python
