// The C++ user of the generated library: the header-only wrapper <model>_hierbal.hpp (RAII
// controller, enum classes, named views of the buffers, Eigen maps). Built with
// -DHB_MODEL_ID=<model>; it balances the robot at its nominal stance for one second of steps and
// checks the wrapper against the C API (the same torques bit for bit from a second context), the
// enum names against the library's, a refused parameter, a move of the controller and the Eigen
// view; it exits 1 on any difference.
#include <Eigen/Core>  // before the wrapper: Span::eigen()

#include <cmath>
#include <cstdio>
#include <cstring>
#include <utility>

#define HB_STR_(a) #a
#define HB_STR(a) HB_STR_(a)
#define HB_CAT_(a, b) a##b
#define HB_CAT(a, b) HB_CAT_(a, b)
#include HB_STR(HB_CAT(HB_MODEL_ID, _hierbal.hpp))

namespace m = hierbal::HB_MODEL_ID;

static int failures = 0;
static void expect(bool ok, const char* what) {
  if (!ok) {
    std::fprintf(stderr, "FAILED: %s\n", what);
    ++failures;
  }
}

int main() {
  m::Controller ctrl;
  expect(ctrl.set_variant(static_cast<m::Variant>(0)), "set_variant (the first hierarchy)");
  expect(!ctrl.set_variant(static_cast<m::Variant>(99)), "an unknown variant is refused");
  const auto q = m::q0();
  std::array<double, m::nv> v{};
  m::References ref;
  expect(ctrl.references_at(q.data(), ref) == m::BadInput::none, "references_at");
  m::StepOutput out;

  // the C API on a context of its own, for the same steps
  auto* c = HB_CAT(HB_MODEL_ID, _hb_alloc)();
  HB_CAT(HB_MODEL_ID, _hb_set_variant)(c, 0);
  static double c_out[sizeof(out.buffer) / sizeof(double)];
  int same = 1;
  for (int k = 0; k < 1000; ++k) {
    const m::Status st = ctrl.step(q.data(), v.data(), ref, out);
    const int cst = HB_CAT(HB_MODEL_ID, _hb_step)(c, q.data(), v.data(), ref.buffer.data(), c_out);
    same &= static_cast<int>(st) == cst && st == out.status();
    same &= std::memcmp(out.tau().data, c_out, sizeof(double) * m::nj) == 0;
    expect(st == m::Status::ok, "every step ok");
  }
  HB_CAT(HB_MODEL_ID, _hb_free)(c);
  expect(same, "the wrapper's torques are the C API's, bit for bit");
  // F_bal: the contacts' forces stacked; the Span and its Eigen map agree
  bool same_F = out.F_bal().size == static_cast<std::size_t>(out.F_bal().eigen().size());
  double F_abs = 0.0;
  for (std::size_t i = 0; i < out.F_bal().size; ++i) {
    same_F = same_F && out.F_bal()[i] == out.F_bal().eigen()(static_cast<Eigen::Index>(i));
    F_abs = std::fmax(F_abs, std::fabs(out.F_bal()[i]));
  }
  expect(same_F && F_abs > 0.0, "Span and its Eigen map read the same contact forces");
  double tau_sq = 0.0;
  for (double t : out.tau()) tau_sq += t * t;
  expect(std::fabs(out.tau().eigen().squaredNorm() - tau_sq) <= 1e-12 * tau_sq, "Eigen map of tau");

  // names: the library's, by enum class
  expect(std::strcmp(m::name(m::Status::qp_fallback), "qp_fallback") == 0, "name(Status)");
  expect(std::strcmp(m::name(m::BadInput::q_nonfinite), "q_nonfinite") == 0, "name(BadInput)");
  expect(std::strcmp(m::name(m::ParamField::tau_max), "tau_max") == 0, "name(ParamField)");
  expect(std::strcmp(m::name(m::QpStatus::infeasible), "infeasible") == 0, "name(QpStatus)");
  expect(std::strcmp(m::name(static_cast<m::Status>(-3)), "unknown") == 0, "name of an unknown code");

  // parameters: a refused vector changes nothing
  m::Params p = ctrl.params();
  p.relax_linear() = -1.0;
  expect(ctrl.set_params(p) == m::ParamsRefusal::range, "relax_linear < 0 refused as out of range");
  expect(ctrl.params().buffer == m::default_params().buffer, "a refused vector changes nothing");
  p = m::default_params();
  p.watchdog_steps() = 10;
  expect(ctrl.set_params(p) == m::ParamsRefusal::none && ctrl.params().watchdog_steps() == 10, "watchdog set");

  // move: the context goes with the object
  m::Controller moved(std::move(ctrl));
  expect(ctrl.get() == nullptr && moved.get() != nullptr, "a moved-from controller holds nothing");
  expect(moved.step(q.data(), v.data(), ref, out) == m::Status::ok, "the moved controller steps");
  std::printf("C++ wrapper of %s %s: 1000 steps as the C API, max |F_bal| %.2f, %d failures\n", m::model_name,
              m::version(), F_abs, failures);
  return failures ? 1 : 0;
}
