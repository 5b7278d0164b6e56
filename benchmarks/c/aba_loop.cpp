// Tight-loop timing of Pinocchio's articulated-body algorithm (aba) on a serial arm.
//
// Built against the headers and library of the `pin` wheel (see benchmarks/harness.py):
//
//   c++ -O3 ... -std=c++17 aba_loop.cpp -lpinocchio_default
//
// Usage: aba_loop MODEL STATES CALLS
//   MODEL   text file: "n gx gy gz", then one line per joint, from the base:
//           kind (0 revolute about z, 1 prismatic along z),
//           placement in the parent joint frame: R (9 numbers, row-major) and p (3),
//           mass, centre of mass (3), inertia about the centre of mass (9, row-major),
//           armature (reflected rotor inertia added to M_ii)
//   STATES  text file: "n K" then K lines of q (n) qdot (n) tau (n)
//   CALLS   number of timed calls; the K states are used in turn
// Prints the same three lines as loop.c: first, ns_per_call, checksum.
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <fstream>
#include <vector>

#include <pinocchio/multibody.hpp>
#include <pinocchio/algorithm/aba.hpp>

static double now_ns() {
  timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return 1e9 * static_cast<double>(ts.tv_sec) + static_cast<double>(ts.tv_nsec);
}

static pinocchio::Model read_model(const char *path) {
  std::ifstream in(path);
  int n = 0;
  Eigen::Vector3d g;
  in >> n >> g[0] >> g[1] >> g[2];
  pinocchio::Model model;
  pinocchio::JointIndex parent = 0;
  Eigen::VectorXd armature(n);
  for (int i = 0; i < n; ++i) {
    int kind = 0;
    Eigen::Matrix3d R, I;
    Eigen::Vector3d p, com;
    double mass = 0.0;
    in >> kind;
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) in >> R(r, c);
    in >> p[0] >> p[1] >> p[2] >> mass >> com[0] >> com[1] >> com[2];
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) in >> I(r, c);
    in >> armature[i];
    const pinocchio::SE3 placement(R, p);
    const std::string name = "joint" + std::to_string(i + 1);
    if (kind == 0)
      parent = model.addJoint(parent, pinocchio::JointModelRZ(), placement, name);
    else
      parent = model.addJoint(parent, pinocchio::JointModelPZ(), placement, name);
    model.appendBodyToJoint(parent, pinocchio::Inertia(mass, com, I), pinocchio::SE3::Identity());
  }
  if (!in) {
    std::fprintf(stderr, "bad model file\n");
    std::exit(2);
  }
  model.armature = armature;
  model.gravity.linear(g);
  return model;
}

int main(int argc, char **argv) {
  if (argc != 4) {
    std::fprintf(stderr, "usage: %s MODEL STATES CALLS\n", argv[0]);
    return 2;
  }
  const pinocchio::Model model = read_model(argv[1]);
  pinocchio::Data data(model);
  std::ifstream in(argv[2]);
  int n = 0, K = 0;
  in >> n >> K;
  const long long calls = std::atoll(argv[3]);
  if (n != model.nv || K < 1 || calls < 1) {
    std::fprintf(stderr, "bad states file\n");
    return 2;
  }
  std::vector<Eigen::VectorXd> q(K, Eigen::VectorXd(n)), v(K, Eigen::VectorXd(n)), tau(K, Eigen::VectorXd(n));
  for (int k = 0; k < K; ++k) {
    for (int i = 0; i < n; ++i) in >> q[k][i];
    for (int i = 0; i < n; ++i) in >> v[k][i];
    for (int i = 0; i < n; ++i) in >> tau[k][i];
  }
  if (!in) {
    std::fprintf(stderr, "bad states file\n");
    return 2;
  }
  pinocchio::aba(model, data, q[0], v[0], tau[0]);
  std::printf("first");
  for (int i = 0; i < n; ++i) std::printf(" %.17g", data.ddq[i]);
  std::printf("\n");
  for (long long c = 0; c < calls / 10 + 1; ++c) pinocchio::aba(model, data, q[0], v[0], tau[0]);
  double checksum = 0.0;
  int k = 0;
  const double t0 = now_ns();
  for (long long c = 0; c < calls; ++c) {
    pinocchio::aba(model, data, q[k], v[k], tau[k]);
    if (++k == K) k = 0;
    checksum += data.ddq[0];
  }
  const double t1 = now_ns();
  std::printf("ns_per_call %.6g\n", (t1 - t0) / static_cast<double>(calls));
  std::printf("checksum %.17g\n", checksum);
  return 0;
}
