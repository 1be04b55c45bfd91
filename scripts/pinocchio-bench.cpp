// Pinocchio's reference figures beside `pursuit bench`: the fused FK + J + J̇ of a frame and
// the fused tick (FK + J + J̇ + a 6×6 solve q̈ = J⁻¹(a − J̇q̇)), as the issues quote them.
//
//   pinocchio-bench URDF FRAME [--ticks N --stage kinematics|tick|empty]
//
// Without --ticks: median over 200 batches of 1000 calls [ns per call] on 1024 seeded random
// configurations within the joint limits, velocities in ±1 rad/s, printed as JSON. With
// --ticks N: N calls of one stage untimed (for an instruction count by callgrind; run by
// scripts/pinocchio-bench.sh). Built and run by scripts/pinocchio-bench.sh.
#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/algorithm/kinematics.hpp>
#include <pinocchio/parsers/urdf.hpp>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <random>
#include <string>
#include <vector>

namespace pin = pinocchio;

int main(int argc, char **argv) {
  if (argc < 3) {
    std::fprintf(stderr, "usage: pinocchio-bench URDF FRAME [--ticks N --stage S]\n");
    return 2;
  }
  long ticks = -1;
  std::string stage = "tick";
  for (int i = 3; i + 1 < argc; i += 2) {
    if (!std::strcmp(argv[i], "--ticks")) ticks = std::atol(argv[i + 1]);
    if (!std::strcmp(argv[i], "--stage")) stage = argv[i + 1];
  }
  pin::Model model;
  pin::urdf::buildModel(argv[1], model);
  pin::Data data(model);
  const auto frame = model.getFrameId(argv[2]);
  if (frame >= model.frames.size()) {
    std::fprintf(stderr, "no frame %s\n", argv[2]);
    return 2;
  }
  const int nv = model.nv;
  std::mt19937_64 rng(42);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  std::vector<Eigen::VectorXd> qs, vs;
  for (int k = 0; k < 1024; ++k) {
    Eigen::VectorXd q(model.nq), v(nv);
    for (int i = 0; i < model.nq; ++i) {
      double lo = std::max(model.lowerPositionLimit[i], -M_PI);
      double hi = std::min(model.upperPositionLimit[i], M_PI);
      q[i] = lo + (hi - lo) * unit(rng);
    }
    for (int i = 0; i < nv; ++i) v[i] = 2.0 * unit(rng) - 1.0;
    qs.push_back(q);
    vs.push_back(v);
  }
  pin::Data::Matrix6x J(6, nv), dJ(6, nv);
  Eigen::Matrix<double, 6, 1> a;
  a << 0.1, -0.2, 0.3, 0.0, 0.1, -0.1;
  Eigen::VectorXd qdd(nv);
  double sink = 0.0;
  auto kin = [&](long i) {
    const auto &q = qs[i % 1024];
    const auto &v = vs[i % 1024];
    pin::computeJointJacobiansTimeVariation(model, data, q, v);
    pin::updateFramePlacement(model, data, frame);
    J.setZero();
    dJ.setZero();
    pin::getFrameJacobian(model, data, frame, pin::LOCAL_WORLD_ALIGNED, J);
    pin::getFrameJacobianTimeVariation(model, data, frame, pin::LOCAL_WORLD_ALIGNED, dJ);
  };
  auto tick = [&](long i) {
    kin(i);
    Eigen::Matrix<double, 6, 6> J6 = J.leftCols<6>();
    Eigen::Matrix<double, 6, 1> rhs = a - dJ * vs[i % 1024];
    qdd.head<6>() = J6.partialPivLu().solve(rhs);
    sink += qdd[0];
  };
  if (ticks >= 0) {
    for (long i = 0; i < ticks; ++i) {
      if (stage == "kinematics") {
        kin(i);
        sink += J(0, 0) + dJ(0, 0);
      } else if (stage == "tick") {
        tick(i);
      } else {
        sink += qs[i % 1024][0];
      }
    }
    std::printf("%g\n", sink);
    return 0;
  }
  auto median_ns = [&](auto &&f) {
    const int batch = 1000, batches = 200;
    for (int i = 0; i < batch; ++i) f(i);
    std::vector<double> per;
    for (int b = 0; b < batches; ++b) {
      auto t0 = std::chrono::steady_clock::now();
      for (int i = 0; i < batch; ++i) f(long(b) * batch + i);
      auto t1 = std::chrono::steady_clock::now();
      per.push_back(std::chrono::duration<double, std::nano>(t1 - t0).count() / batch);
    }
    std::sort(per.begin(), per.end());
    return per[per.size() / 2];
  };
  double kin_ns = median_ns([&](long i) {
    kin(i);
    sink += J(0, 0);
  });
  double tick_ns = median_ns(tick);
  std::printf("{\"robot\": \"%s\", \"nv\": %d, \"fk_j_jdot_ns\": %.1f, \"fused_tick_ns\": %.1f, "
              "\"sink\": %g}\n",
              model.name.c_str(), nv, kin_ns, tick_ns, sink == 12345.0 ? 1.0 : 0.0);
  return 0;
}
