// Pinocchio's timing of the algorithms `teleop-model bench` times, by the
// same method: 256 seeded random configurations inside the joint limits,
// blocks of calls sized to about 1 ms, the median of the per-call block
// times. Built and run by `common/core/benches/pinocchio-bench` against the
// Pinocchio that CI installs from PyPI (headers and libraries of the `pin`
// wheel); prints one JSON line with the same keys as `teleop-model bench`.
//
// Usage: pinocchio-bench URDF TIP_LINK [SECONDS]
// The chain from the root to TIP_LINK is kept; every joint not on it is
// locked at zero (as `teleop-model` carries off-chain links as payload).

#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/algorithm/kinematics.hpp>
#include <pinocchio/algorithm/model.hpp>
#include <pinocchio/algorithm/rnea.hpp>
#include <pinocchio/parsers/urdf.hpp>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <random>
#include <string>
#include <vector>

namespace pin = pinocchio;
using Clock = std::chrono::steady_clock;

template <class F> double time_ns(double budget, int configs, F f) {
  auto start = Clock::now();
  long calls = 0;
  auto secs = [](Clock::time_point a) {
    return std::chrono::duration<double>(Clock::now() - a).count();
  };
  while (secs(start) < 0.02) {
    f(calls % configs);
    ++calls;
  }
  double per_call = secs(start) / double(calls);
  long block = std::clamp(long(1e-3 / per_call), 1L, 100000L);
  std::vector<double> samples;
  start = Clock::now();
  long k = 0;
  while (secs(start) < budget && samples.size() < 2001) {
    auto t = Clock::now();
    for (long b = 0; b < block; ++b) {
      f(k % configs);
      ++k;
    }
    samples.push_back(std::chrono::duration<double, std::nano>(Clock::now() - t).count() /
                      double(block));
  }
  std::sort(samples.begin(), samples.end());
  return samples[samples.size() / 2];
}

int main(int argc, char** argv) {
  if (argc < 3) {
    std::fprintf(stderr, "usage: %s URDF TIP_LINK [SECONDS]\n", argv[0]);
    return 2;
  }
  double seconds = argc > 3 ? std::atof(argv[3]) : 10.0;
  pin::Model full;
  pin::urdf::buildModel(argv[1], full);
  if (!full.existFrame(argv[2])) {
    std::fprintf(stderr, "%s: no frame `%s`\n", argv[1], argv[2]);
    return 2;
  }
  // Joints on the chain to the tip.
  std::vector<bool> on_chain(full.njoints, false);
  for (pin::JointIndex j = full.frames[full.getFrameId(argv[2])].parentJoint; j > 0;
       j = full.parents[j])
    on_chain[j] = true;
  std::vector<pin::JointIndex> lock;
  for (pin::JointIndex j = 1; j < pin::JointIndex(full.njoints); ++j)
    if (!on_chain[j]) lock.push_back(j);
  pin::Model model = pin::buildReducedModel(full, lock, pin::neutral(full));
  pin::Data data(model);

  const int configs = 256;
  std::mt19937_64 rng(1);
  std::uniform_real_distribution<double> unit(0.0, 1.0), vel(-1.0, 1.0);
  std::vector<Eigen::VectorXd> qs, vs;
  for (int i = 0; i < configs; ++i) {
    Eigen::VectorXd q(model.nq), v(model.nv);
    for (int k = 0; k < model.nq; ++k) {
      double lo = model.lowerPositionLimit[k], hi = model.upperPositionLimit[k];
      if (!(hi > lo) || hi - lo > 2 * M_PI) lo = -M_PI, hi = M_PI;
      q[k] = lo + (hi - lo) * unit(rng);
    }
    for (int k = 0; k < model.nv; ++k) v[k] = vel(rng);
    qs.push_back(q);
    vs.push_back(v);
  }
  double budget = std::max(seconds / 6.0, 0.05);
  volatile double sink = 0.0;
  double rnea_ns = time_ns(budget, configs, [&](int i) {
    sink = pin::rnea(model, data, qs[i], vs[i], vs[(i + 1) % configs])[0];
  });
  // Both of Pinocchio's conventions; the faster is the reference. Its crba
  // fills the upper triangle only; teleop's returns the full matrix.
  double crba_local_ns = time_ns(budget, configs, [&](int i) {
    sink = pin::crba(model, data, qs[i], pin::Convention::LOCAL)(0, 0);
  });
  double crba_world_ns = time_ns(budget, configs, [&](int i) {
    sink = pin::crba(model, data, qs[i], pin::Convention::WORLD)(0, 0);
  });
  double aba_local_ns = time_ns(budget, configs, [&](int i) {
    sink = pin::aba(model, data, qs[i], vs[i], vs[(i + 1) % configs], pin::Convention::LOCAL)[0];
  });
  double aba_world_ns = time_ns(budget, configs, [&](int i) {
    sink = pin::aba(model, data, qs[i], vs[i], vs[(i + 1) % configs], pin::Convention::WORLD)[0];
  });
  double crba_ns = std::min(crba_local_ns, crba_world_ns);
  double aba_ns = std::min(aba_local_ns, aba_world_ns);
  double fk_ns = time_ns(budget, configs, [&](int i) {
    pin::forwardKinematics(model, data, qs[i]);
    sink = data.oMi[model.njoints - 1].translation()[0];
  });
  double jacobian_ns = time_ns(budget, configs, [&](int i) {
    sink = pin::computeJointJacobians(model, data, qs[i])(0, 0);
  });
  (void)sink;
  auto r = [](double x) { return std::round(x * 10.0) / 10.0; };
  std::printf(
      "{\"nv\":%d,\"rnea_ns\":%.1f,\"crba_ns\":%.1f,\"aba_ns\":%.1f,\"fk_ns\":%.1f,"
      "\"jacobian_ns\":%.1f,\"crba_local_ns\":%.1f,\"crba_world_ns\":%.1f,"
      "\"aba_local_ns\":%.1f,\"aba_world_ns\":%.1f}\n",
      model.nv, r(rnea_ns), r(crba_ns), r(aba_ns), r(fk_ns), r(jacobian_ns), r(crba_local_ns),
      r(crba_world_ns), r(aba_local_ns), r(aba_world_ns));
  return 0;
}
