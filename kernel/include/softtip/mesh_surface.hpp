// A surface from data (a triangle mesh, a height map): the exact distance to the triangles
// (softtip_pin/physics/mesh_surface.py, written out in the same order). coal's point query names the
// closest triangle (a coal::Sphere(0) at x against the BVHModelOBBRSS of the triangles, the tree given
// first: its id is b1); the closest point, its Voronoi region, the sign, n and H are this file's, so the two
// backends give the same bits when coal names the same triangle (the same library, the same tree).
#pragma once
#include <atomic>
#include <cmath>
#include <memory>
#include <vector>

#include <Eigen/Core>

#include <coal/BVH/BVH_model.h>
#include <coal/collision.h>
#include <coal/collision_data.h>
#include <coal/distance.h>
#include <coal/shape/geometric_shapes.h>

namespace softtip {

constexpr double MESH_ALIGN_TOL = 1e-12;  // mesh_surface.ALIGN_TOL
enum MeshRegion { FACE = 0, EDGE_AB = 1, EDGE_BC = 2, EDGE_CA = 3, VERT_A = 4, VERT_B = 5, VERT_C = 6 };

struct MeshModel {
  std::vector<double> V;    // nv x 3 (world) [m]
  std::vector<long> F;      // nf x 3
  std::vector<double> fn;   // nf x 3 face normals
  std::vector<double> en;   // nf x 3 x 3 edge pseudo-normals (AB, BC, CA)
  std::vector<double> vn;   // nv x 3 angle-weighted vertex normals
  std::vector<long> nb;     // nf x 3 the face across each edge (-1 on a border)
  std::shared_ptr<coal::BVHModel<coal::OBBRSS>> bvh;
  unsigned long long id = 0;  // unique per built mesh (the per-thread cache's key: an address can be reused)
};

inline unsigned long long next_mesh_id() {
  static std::atomic<unsigned long long> n{0};
  return ++n;
}

// Ericson's closest point on the triangle abc to p and its region (mesh_surface.closest_on_triangle).
inline int closest_on_triangle(const double p[3], const double *a, const double *b, const double *c, double out[3]) {
  const double p0 = p[0], p1 = p[1], p2 = p[2], a0 = a[0], a1 = a[1], a2 = a[2];
  const double ab0 = b[0] - a0, ab1 = b[1] - a1, ab2 = b[2] - a2;
  const double ac0 = c[0] - a0, ac1 = c[1] - a1, ac2 = c[2] - a2;
  const double ap0 = p0 - a0, ap1 = p1 - a1, ap2 = p2 - a2;
  const double d1 = ab0 * ap0 + ab1 * ap1 + ab2 * ap2;
  const double d2 = ac0 * ap0 + ac1 * ap1 + ac2 * ap2;
  if (d1 <= 0.0 && d2 <= 0.0) {
    out[0] = a0, out[1] = a1, out[2] = a2;
    return VERT_A;
  }
  const double bp0 = p0 - b[0], bp1 = p1 - b[1], bp2 = p2 - b[2];
  const double d3 = ab0 * bp0 + ab1 * bp1 + ab2 * bp2;
  const double d4 = ac0 * bp0 + ac1 * bp1 + ac2 * bp2;
  if (d3 >= 0.0 && d4 <= d3) {
    out[0] = b[0], out[1] = b[1], out[2] = b[2];
    return VERT_B;
  }
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0) {
    const double v = d1 / (d1 - d3);
    out[0] = a0 + v * ab0, out[1] = a1 + v * ab1, out[2] = a2 + v * ab2;
    return EDGE_AB;
  }
  const double cp0 = p0 - c[0], cp1 = p1 - c[1], cp2 = p2 - c[2];
  const double d5 = ab0 * cp0 + ab1 * cp1 + ab2 * cp2;
  const double d6 = ac0 * cp0 + ac1 * cp1 + ac2 * cp2;
  if (d6 >= 0.0 && d5 <= d6) {
    out[0] = c[0], out[1] = c[1], out[2] = c[2];
    return VERT_C;
  }
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0) {
    const double w = d2 / (d2 - d6);
    out[0] = a0 + w * ac0, out[1] = a1 + w * ac1, out[2] = a2 + w * ac2;
    return EDGE_CA;
  }
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0) {
    const double w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
    out[0] = b[0] + w * (c[0] - b[0]), out[1] = b[1] + w * (c[1] - b[1]), out[2] = b[2] + w * (c[2] - b[2]);
    return EDGE_BC;
  }
  const double denom = 1.0 / (va + vb + vc);
  const double v = vb * denom, w = vc * denom;
  out[0] = a0 + ab0 * v + ac0 * w, out[1] = a1 + ab1 * v + ac1 * w, out[2] = a2 + ab2 * v + ac2 * w;
  return FACE;
}

// The closest triangle to x: coal's point query (a fresh result each time: a reused one keeps min(old, new)).
inline long mesh_closest_triangle(const MeshModel &m, const Eigen::Vector3d &x) {
  static thread_local coal::Sphere point(0.0);
  coal::DistanceRequest req;
  coal::DistanceResult res;
  const coal::Transform3s I = coal::Transform3s::Identity();
  coal::Transform3s Tx = coal::Transform3s::Identity();
  Tx.setTranslation(coal::Vec3s(x[0], x[1], x[2]));
  coal::distance(m.bvh.get(), I, &point, Tx, req, res);
  return static_cast<long>(res.b1);
}

// (phi, c, region) on the triangle tri (MeshSurface._feature_on): the signed distance from the pseudo-normal.
inline double mesh_feature_on(const MeshModel &m, const Eigen::Vector3d &x, long tri, double c[3], int &region) {
  const long ia = m.F[3 * tri], ib = m.F[3 * tri + 1], ic = m.F[3 * tri + 2];
  const double p[3] = {x[0], x[1], x[2]};
  region = closest_on_triangle(p, &m.V[3 * ia], &m.V[3 * ib], &m.V[3 * ic], c);
  const double w0 = p[0] - c[0], w1 = p[1] - c[1], w2 = p[2] - c[2];
  const double d = std::sqrt(w0 * w0 + w1 * w1 + w2 * w2);
  const double *pn;
  if (region == FACE)
    pn = &m.fn[3 * tri];
  else if (region <= EDGE_CA)
    pn = &m.en[9 * tri + 3 * (region - EDGE_AB)];
  else
    pn = &m.vn[3 * (region == VERT_A ? ia : (region == VERT_B ? ib : ic))];
  const double s = w0 * pn[0] + w1 * pn[1] + w2 * pn[2];
  return s < 0.0 ? -d : d;
}

// The region on its boundary over a flat patch (MeshSurface._settle).
inline int mesh_settle(const MeshModel &m, const double n[3], long tri, int region) {
  const double *f = &m.fn[3 * tri];
  if (n[0] * f[0] + n[1] * f[1] + n[2] * f[2] >= 1.0 - MESH_ALIGN_TOL) return FACE;
  if (region <= EDGE_CA) {
    const long j = m.nb[3 * tri + (region - EDGE_AB)];
    if (j >= 0) {
      const double *g = &m.fn[3 * j];
      if (n[0] * g[0] + n[1] * g[1] + n[2] * g[2] >= 1.0 - MESH_ALIGN_TOL) return FACE;
    }
    return region;
  }
  const int k = region - VERT_A;
  const int edges[2] = {k, (k + 2) % 3};
  for (int edge : edges) {
    const double *pa = &m.V[3 * m.F[3 * tri + edge]], *pb = &m.V[3 * m.F[3 * tri + (edge + 1) % 3]];
    const double g0 = pb[0] - pa[0], g1 = pb[1] - pa[1], g2 = pb[2] - pa[2];
    const double gg = std::sqrt(g0 * g0 + g1 * g1 + g2 * g2);
    if (std::abs(n[0] * g0 + n[1] * g1 + n[2] * g2) <= MESH_ALIGN_TOL * gg) return EDGE_AB + edge;
  }
  return region;
}

// The kernel's shortcut (not in the Python reference; the same triangle but in exact ties): the triangles within
// Rs of a point x0, gathered once by coal (a sphere of Rs against the tree, every overlapping triangle), answer
// every query x with min_S dist(x) < Rs' - |x - x0| (Rs' = Rs less a nanometre of margin): a triangle outside S
// is farther than Rs from x0, so farther than Rs - |x - x0| from x, and the closest is in S. Otherwise (the
// tip moved about MESH_CACHE_MARGIN) the set is gathered again where the tip is. Per thread, keyed by the mesh:
// it is a property of the mesh and x0 only, so whoever queried before (another plant, the oracle) cannot make
// it wrong.
constexpr double MESH_CACHE_MARGIN = 5e-4;  // [m] Rs = |phi(x0)| + this (halved while S has > 96 triangles)
constexpr size_t MESH_CACHE_MAX = 96;
struct MeshCache {
  unsigned long long mesh = 0;
  Eigen::Vector3d x0 = Eigen::Vector3d::Zero();
  double radius = -1.0;  // Rs' (negative: nothing cached)
  std::vector<long> tris;
};

inline void mesh_cache_fill(const MeshModel &m, const Eigen::Vector3d &x, MeshCache &k) {
  k.mesh = m.id;
  k.x0 = x;
  k.radius = -1.0;
  k.tris.clear();
  const long t0 = mesh_closest_triangle(m, x);
  double c[3];
  int region;
  const double d0 = std::abs(mesh_feature_on(m, x, t0, c, region));
  coal::Transform3s Tx = coal::Transform3s::Identity();
  Tx.setTranslation(coal::Vec3s(x[0], x[1], x[2]));
  const coal::Transform3s I = coal::Transform3s::Identity();
  for (double margin = MESH_CACHE_MARGIN; margin > 1e-6; margin *= 0.5) {
    const double Rs = d0 + margin;
    coal::Sphere ball(Rs);
    coal::CollisionRequest req(coal::NO_REQUEST, MESH_CACHE_MAX + 1);
    coal::CollisionResult res;
    coal::collide(m.bvh.get(), I, &ball, Tx, req, res);
    if (res.numContacts() > MESH_CACHE_MAX) continue;
    for (size_t i = 0; i < res.numContacts(); ++i) k.tris.push_back(static_cast<long>(res.getContact(i).b1));
    bool has_t0 = false;
    for (long t : k.tris) has_t0 = has_t0 || t == t0;
    if (!has_t0) k.tris.push_back(t0);
    k.radius = Rs - 1e-9;
    return;
  }
}

// The closest triangle to x through the cache (coal's point query when the certificate fails).
inline long mesh_closest_cached(const MeshModel &m, const Eigen::Vector3d &x) {
  static thread_local MeshCache k;
  for (int attempt = 0; attempt < 2; ++attempt) {
    if (k.mesh == m.id && k.radius < 0.0 && (x - k.x0).norm() < MESH_CACHE_MARGIN) break;  // failed here lately
    if (k.mesh == m.id && k.radius > 0.0) {
      const double moved = (x - k.x0).norm();
      const double p[3] = {x[0], x[1], x[2]};
      double best = INFINITY, c[3];
      long tri = -1;
      for (long t : k.tris) {
        const long ia = m.F[3 * t], ib = m.F[3 * t + 1], ic = m.F[3 * t + 2];
        closest_on_triangle(p, &m.V[3 * ia], &m.V[3 * ib], &m.V[3 * ic], c);
        const double w0 = p[0] - c[0], w1 = p[1] - c[1], w2 = p[2] - c[2];
        const double dd = w0 * w0 + w1 * w1 + w2 * w2;
        if (dd < best) best = dd, tri = t;
      }
      if (tri >= 0 && std::sqrt(best) < k.radius - moved) return tri;
    }
    if (attempt == 0) mesh_cache_fill(m, x, k);
  }
  return mesh_closest_triangle(m, x);  // far from every surface (free flight): the tree each time
}

inline double mesh_phi(const MeshModel &m, const Eigen::Vector3d &x) {
  double c[3];
  int region;
  return mesh_feature_on(m, x, mesh_closest_cached(m, x), c, region);
}

// phi, n = (x - c)/phi and H per region (MeshSurface.local): 0 on a face, (I - nn^T - ee^T)/phi on an edge's
// wedge, (I - nn^T)/phi in a vertex's cone.
template <typename Local>
inline void mesh_local(const MeshModel &m, const Eigen::Vector3d &x, Local &out) {
  double c[3];
  int region;
  const long tri = mesh_closest_cached(m, x);
  const double phi = mesh_feature_on(m, x, tri, c, region);
  out.phi = phi;
  for (auto &row : out.H)
    for (double &h : row) h = 0.0;
  if (phi == 0.0) {
    for (int i = 0; i < 3; ++i) out.n[i] = m.fn[3 * tri + i];
    return;
  }
  const double n[3] = {(x[0] - c[0]) / phi, (x[1] - c[1]) / phi, (x[2] - c[2]) / phi};
  for (int i = 0; i < 3; ++i) out.n[i] = n[i];
  if (region == FACE) return;
  region = mesh_settle(m, n, tri, region);
  if (region == FACE) return;
  const double inv = 1.0 / phi;
  bool edge = false;
  double e[3] = {0.0, 0.0, 0.0};
  if (region <= EDGE_CA) {
    const int k = region - EDGE_AB;
    const double *pa = &m.V[3 * m.F[3 * tri + k]], *pb = &m.V[3 * m.F[3 * tri + (k + 1) % 3]];
    const double g0 = pb[0] - pa[0], g1 = pb[1] - pa[1], g2 = pb[2] - pa[2];
    const double gg = std::sqrt(g0 * g0 + g1 * g1 + g2 * g2);
    e[0] = g0 / gg, e[1] = g1 / gg, e[2] = g2 / gg;
    edge = true;
  }
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) {
      double h = (i == j ? 1.0 : 0.0) - n[i] * n[j];
      if (edge) h = h - e[i] * e[j];
      out.H[i][j] = h * inv;
    }
}

}  // namespace softtip
