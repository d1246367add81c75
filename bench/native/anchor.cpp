// The native anchor of issue 22: fpic-jax's two benchmark closed loops as plain C++17, for the
// speed bench (bench/bench_native.py) to time JAX and numba against. Built by
// bench/native_anchor.py with the host g++ (-O3 -march=native, no fast-math), loaded by ctypes.
//
// 1. The PUMA loop (fpic_jax.puma_scenario("wspd", "rotation")): the arm of Eq. 33 (exact plant,
//    approximate model), WSPD with its weighted sums, the 4-D abstract rotation (Algorithm 1,
//    O built explicitly), explicit Euler, δt = 1 ms: a line-by-line port of
//    bench/reference_numba.py's _run (controller wspd, deformation rotation, no ramp). The sums
//    take the firmware's weights (weights.hpp's forgetting_weights, Eq. 34) and soe constants
//    (kernel.hpp's SoeSum::configure) and run them on eight lanes: e (3), ė (3) and two zero
//    pads, so each tap or term is one 8-wide multiply-add (a vector extension, nothing
//    reassociated). The firmware's own History / SoeSum loops are written for the board and
//    vectorise poorly here (measured 1.5–2.5x slower per step on the bench host).
// 2. The DC-motor rig loop `fpic tune` runs (tuning.default_objective: WSPD + rotation,
//    encoder sensing, the identity model, δt = 4 ms with 8 plant sub-steps): the firmware's
//    Controller<double> (controller.hpp, cross-checked against fpic_jax by
//    tests/test_firmware_in_loop.py; its History's weighted sum replaced by a host-speed one,
//    FastHistory below) on qemu_rig::MotorPlant (plant.hpp, fpic_jax's DCMotor).
//    The nominal trajectory is read from arrays (fpic_jax.step_inputs).
//
// Every entry point returns the status bits of fpic_jax.Status (0 ok; 1 non-finite, 2 diverged,
// 4 R exceeded stop the run) and writes the first stopping step (or N) to *step.
#include <atomic>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <thread>
#include <vector>

#include "capi_types.hpp"
#include "controller.hpp"
#include "kernel.hpp"
#include "plant.hpp"
#include "weights.hpp"

namespace {

constexpr int kLanes = 8;  // e0..2, ė0..2, 2 pads
constexpr int kNonfinite = 1, kDiverged = 2, kRExceeded = 4;

// ---------------------------------------------------------------------------- the PUMA arm
// par = [Θ1, L2, L3, m2, m3, g]
void puma_M(const double* q, const double* par, double M[3][3]) {
    const double Th1 = par[0], L2 = par[1], L3 = par[2], m2 = par[3], m3 = par[4];
    const double C2 = std::cos(q[1]), C3 = std::cos(q[2]), C23 = std::cos(q[1] + q[2]);
    M[0][0] = (Th1 + 0.25 * m2 * (L2 * L2) * (C2 * C2) + 0.25 * m3 * (L3 * L3) * (C23 * C23) +
               m3 * (L2 * L2) * (C2 * C2) + 0.5 * m3 * L2 * L3 * C23 * C2);
    M[0][1] = M[0][2] = M[1][0] = M[2][0] = 0.0;
    M[1][1] = 0.25 * m2 * (L2 * L2) + 0.25 * m3 * (L3 * L3) + m3 * (L2 * L2) + 0.5 * m3 * L3 * L2 * C3;
    M[1][2] = 0.25 * m3 * (L3 * L3) + 0.25 * m3 * L3 * L2 * C3;
    M[2][1] = M[1][2];
    M[2][2] = 0.25 * m3 * (L3 * L3);
}

void puma_h(const double* q, const double* qd, const double* par, double* h) {
    const double L2 = par[1], L3 = par[2], m2 = par[3], m3 = par[4], g = par[5];
    const double C2 = std::cos(q[1]), S2 = std::sin(q[1]), S3 = std::sin(q[2]);
    const double C23 = std::cos(q[1] + q[2]), S23 = std::sin(q[1] + q[2]);
    const double qd1 = qd[0], qd2 = qd[1], qd3 = qd[2];
    h[0] = ((-0.5 * m2 * (L2 * L2) * C2 * S2 * qd2 - 0.5 * m3 * (L3 * L3) * C23 * S23 * (qd2 + qd3) -
             2.0 * m3 * (L2 * L2) * C2 * S2 * qd2) * qd1 +
            (-0.5 * m3 * L2 * L3 * S23 * C2 * (qd2 + qd3) - 0.5 * m3 * L2 * L3 * C23 * S2 * qd2) * qd1);
    h[1] = (-0.5 * m3 * L3 * L2 * S3 * qd3 * qd2 - 0.25 * m3 * L3 * L2 * S3 * (qd3 * qd3) +
            0.25 * m2 * (L2 * L2) * C2 * S2 * (qd1 * qd1) +
            (0.25 * m3 * (L3 * L3) * C23 * S23 + m3 * (L2 * L2) * C2 * S2 +
             0.25 * m3 * L2 * L3 * S23 * C2 + 0.25 * m3 * L2 * L3 * C23 * S2) * (qd1 * qd1) +
            0.5 * m2 * L2 * g * C2 + m3 * g * L2 * C2 + 0.5 * m3 * L3 * g * C23);
    h[2] = (0.25 * m3 * (L3 * L3) * C23 * S23 * (qd1 * qd1) + 0.25 * m3 * L3 * L2 * S23 * C2 * (qd1 * qd1) +
            0.25 * m3 * L3 * L2 * S3 * (qd2 * qd2) + 0.5 * m3 * g * L3 * C23);
}

// x = M⁻¹ b for a symmetric positive definite 3×3 M (Cholesky).
void solve_spd3(const double M[3][3], const double* b, double* x) {
    const double l00 = std::sqrt(M[0][0]);
    const double l10 = M[1][0] / l00, l20 = M[2][0] / l00;
    const double l11 = std::sqrt(M[1][1] - l10 * l10);
    const double l21 = (M[2][1] - l20 * l10) / l11;
    const double l22 = std::sqrt(M[2][2] - l20 * l20 - l21 * l21);
    const double y0 = b[0] / l00, y1 = (b[1] - l10 * y0) / l11;
    const double y2 = (b[2] - l20 * y0 - l21 * y1) / l22;
    x[2] = y2 / l22;
    x[1] = (y1 - l21 * x[2]) / l11;
    x[0] = (y0 - l10 * x[1] - l20 * x[2]) / l00;
}

// q^N = c + a(1 + t/t_grow) sin(ωt) and its derivatives (fpic_jax's PUMA reference).
void nominal(double t, double tg, const double* c, const double* a, const double* w, double* qn,
             double* qdn, double* qddn) {
    for (int j = 0; j < 3; ++j) {
        const double s = std::sin(w[j] * t), co = std::cos(w[j] * t);
        const double amp = a[j] * (1.0 + t / tg);
        qn[j] = c[j] + amp * s;
        qdn[j] = a[j] / tg * s + amp * w[j] * co;
        qddn[j] = 2.0 * a[j] / tg * w[j] * co - amp * (w[j] * w[j]) * s;
    }
}

// Algorithm 1 in R⁴ (A = q̈^Des, B = q̈^S of the previous step, C = q̈^Def of the previous
// step); writes q̈^Def to out; returns false when a norm reaches R.
bool rotation4(const double* A3, const double* B3, const double* C3, double R, double lambda_a,
               double eps_rot, double qdd_max, double* out, double* angle) {
    double A[4], B[4], C[4], nA2 = 0.0, nB2 = 0.0, nC2 = 0.0;
    for (int j = 0; j < 3; ++j) {
        A[j] = A3[j];
        B[j] = B3[j];
        C[j] = C3[j];
        nA2 += A3[j] * A3[j];
        nB2 += B3[j] * B3[j];
        nC2 += C3[j] * C3[j];
    }
    if (std::sqrt(nA2) >= R || std::sqrt(nB2) >= R || std::sqrt(nC2) >= R) return false;
    A[3] = std::sqrt(R * R - nA2);
    B[3] = std::sqrt(R * R - nB2);
    C[3] = std::sqrt(R * R - nC2);
    double BA = 0.0, BB = 0.0;
    for (int j = 0; j < 4; ++j) {
        BA += B[j] * A[j];
        BB += B[j] * B[j];
    }
    double Ap[4], nAp2 = 0.0;
    for (int j = 0; j < 4; ++j) {
        Ap[j] = A[j] - BA / BB * B[j];
        nAp2 += Ap[j] * Ap[j];
    }
    const double nAp = std::sqrt(nAp2), nB = std::sqrt(BB);
    double ep[4], eB[4];
    for (int j = 0; j < 4; ++j) {
        ep[j] = Ap[j] / (eps_rot + nAp);
        eB[j] = B[j] / nB;
    }
    const double phi = std::asin(nAp / R);
    const double theta = lambda_a * phi;
    const double s = std::sin(theta), omc = 1.0 - std::cos(theta);
    double G[4][4];
    for (int r = 0; r < 4; ++r)
        for (int k = 0; k < 4; ++k) G[r][k] = ep[r] * eB[k] - eB[r] * ep[k];
    for (int r = 0; r < 3; ++r) {  // only the first n rows of O·C are needed
        double acc = 0.0;
        for (int k = 0; k < 4; ++k) {
            double G2 = 0.0;
            for (int m = 0; m < 4; ++m) G2 += G[r][m] * G[m][k];
            const double O = (r == k ? 1.0 : 0.0) + G[r][k] * s + G2 * omc;
            acc += O * C[k];
        }
        out[r] = qdd_max * std::tanh(acc / qdd_max);
    }
    *angle = theta;
    return true;
}

}  // namespace

extern "C" {

// The PUMA scenario's constants (shared by every set of a batch).
struct anchor_puma_config {
    int n_steps;      // N
    int H;            // memory length [steps]
    int kernel;       // 0 exact (History + forgetting_weights), 1 soe (SoeSum)
    int K;            // soe terms
    int i_from;       // first step of the metrics
    int reserved;
    double dt, eps, R, qdd_max, eps_rot, t_grow;
    double exact[6], approx[6];          // plant and model [Θ1, L2, L3, m2, m3, g]
    double nom_c[3], nom_a[3], nom_w[3];  // the reference
};

// One set's gains (soe: rates and weights of fpic_jax's Soe.terms, K each).
struct anchor_puma_gains {
    double Lambda, lam, p, lambda_a;
    const double* rates;
    const double* weights;
};

}  // extern "C"

namespace {

// Eight lanes as two 4-wide vectors (GCC/Clang vector extension: lane-wise IEEE arithmetic,
// nothing reassociated; 4 wide is one AVX2 register, and a 64-byte vector type is lowered badly
// without AVX-512): each tap or term of a weighted sum is two 4-wide multiply-adds.
typedef double V4 __attribute__((vector_size(4 * sizeof(double))));
struct Lanes {
    V4 e, d;  // e0..2 and a pad, ė0..2 and a pad
};
inline Lanes operator+(const Lanes& a, const Lanes& b) { return {a.e + b.e, a.d + b.d}; }
inline Lanes operator-(const Lanes& a, const Lanes& b) { return {a.e - b.e, a.d - b.d}; }
inline Lanes operator*(double c, const Lanes& a) { return {c * a.e, c * a.d}; }
inline Lanes& operator+=(Lanes& a, const Lanes& b) { return a = a + b; }

// The weighted sums of both kernels on the lanes (e, ė of the three joints):
// exact: Σ_{ℓ<H} C_ℓ x_{t−ℓ} with C from weights.hpp's forgetting_weights (Eq. 34), a ring of H
//   samples (History's semantics: the past before the start is the first sample);
// soe: kernel.hpp's SoeSum constants (r_k, r_k^H, G_k, w_k/Z from configure), the state
//   s_k ← r_k s_k + x_t − r_k^H x_{t−H} with x_{t−H} from a ring of H + 1 samples (the
//   delay line), output Σ_k (w_k/Z) s_k.
struct Sums {
    int kernel = 0, H = 0, K = 0, slots = 0;
    double c[fpic::kMaxHistory];
    fpic::SoeSum<1, double> soe;  // its constants only
    Lanes ring[2 * (fpic::kMaxHistory + 1)];  // each sample twice: any window is contiguous
    Lanes s[fpic::kMaxSoe];
    int pos = 0;  // slot of the newest sample (its copy at pos + slots)

    bool configure(int kind, double p, double eps, int h, int k, const double* rates,
                   const double* weights) {
        kernel = kind;
        H = h;
        K = k;
        if (kind == 0) {
            slots = h;
            return fpic::forgetting_weights(p, eps, std::size_t(h), c);
        }
        slots = h + 1;
        return soe.configure(rates, weights, std::size_t(k), std::size_t(h));
    }

    // Push sample i (x); out = the weighted sum. Four partial sums (over ℓ or k mod 4), added
    // pairwise at the end: the order a vectorising compiler or XLA's dot may choose; it differs
    // from a sequential sum in the last bits only. (No vector return value: that ABI depends on
    // the ISA -march=native gives.)
    void push_sum(const Lanes& x, int i, Lanes& out) {
        if (i == 0) {
            for (int l = 0; l < 2 * slots; ++l) ring[l] = x;
            pos = 0;
        } else {
            pos = pos + 1 == slots ? 0 : pos + 1;
            ring[pos] = x;
            ring[pos + slots] = x;
        }
        Lanes acc[4] = {};  // locals: kept in registers (out may alias)
        if (kernel == 0) {  // x_{i−ℓ} at pos + H − ℓ
            const Lanes* newest = ring + pos + H;
            int l = 0;
            for (; l + 4 <= H; l += 4)
                for (int u = 0; u < 4; ++u) acc[u] += c[l + u] * newest[-(l + u)];
            for (; l < H; ++l) acc[0] += c[l] * newest[-l];
        } else {
            const Lanes old = ring[pos + 1];  // x_{i−H}: the oldest of the H + 1 slots
            if (i == 0)
                for (int k = 0; k < K; ++k) s[k] = soe.g[k] * x;
            else
                for (int k = 0; k < K; ++k) s[k] = soe.r[k] * s[k] + x - soe.rH[k] * old;
            int k = 0;
            for (; k + 4 <= K; k += 4)
                for (int u = 0; u < 4; ++u) acc[u] += soe.a[k + u] * s[k + u];
            for (; k < K; ++k) acc[0] += soe.a[k] * s[k];
        }
        out = (acc[0] + acc[1]) + (acc[2] + acc[3]);
    }
};

// Per-run storage (kept per thread, not on the stack).
struct PumaWork {
    Sums sums;
};

// One closed-loop run. e_out (N, 3), angle_out (N,) may be null. stats = (Σ|e| over steps
// ≥ i_from and joints / count, max |e| over the same).
int run_puma(const anchor_puma_config& cf, const anchor_puma_gains& gn, PumaWork& w,
             double* e_out, double* angle_out, double* stats, int* step) {
    const int N = cf.n_steps;
    const double dt = cf.dt;
    if (cf.H < 1 || cf.H > int(fpic::kMaxHistory) ||
        !w.sums.configure(cf.kernel, gn.p, cf.eps, cf.H, cf.K, gn.rates, gn.weights))
        return -1;
    double q[3] = {0, 0, 0}, qd[3] = {0, 0, 0}, dfm_prev[3] = {0, 0, 0}, qs_prev[3] = {0, 0, 0};
    double qn[3], qdn[3], qddn[3], des[3], dfm[3], Q[3], qdd[3], rhs[3], hv[3], Mm[3][3];
    Lanes x = {}, sum;
    double sum_abs = 0.0, max_abs = 0.0;
    const double L1 = gn.Lambda, l1 = gn.lam;
    for (int i = 0; i < N; ++i) {
        const double t = i * dt;
        nominal(t, cf.t_grow, cf.nom_c, cf.nom_a, cf.nom_w, qn, qdn, qddn);
        for (int j = 0; j < 3; ++j) {
            x.e[j] = qn[j] - q[j];
            x.d[j] = qdn[j] - qd[j];
        }
        w.sums.push_sum(x, i, sum);
        for (int j = 0; j < 3; ++j)
            des[j] = (qddn[j] + (l1 + L1) * (x.d[j] - L1 * dt * sum.d[j]) +
                      L1 * l1 * (x.e[j] - L1 * dt * sum.e[j]));
        double ang = 0.0;
        if (i == 0) {
            for (int j = 0; j < 3; ++j) dfm[j] = des[j];
        } else if (!rotation4(des, qs_prev, dfm_prev, cf.R, gn.lambda_a, cf.eps_rot, cf.qdd_max, dfm,
                              &ang)) {
            *step = i;
            return kRExceeded;
        }
        puma_M(q, cf.approx, Mm);
        puma_h(q, qd, cf.approx, hv);
        for (int r = 0; r < 3; ++r) Q[r] = Mm[r][0] * dfm[0] + Mm[r][1] * dfm[1] + Mm[r][2] * dfm[2] + hv[r];
        puma_M(q, cf.exact, Mm);
        puma_h(q, qd, cf.exact, hv);
        for (int r = 0; r < 3; ++r) rhs[r] = Q[r] - hv[r];
        solve_spd3(Mm, rhs, qdd);
        if (e_out)
            for (int j = 0; j < 3; ++j) e_out[3 * i + j] = x.e[j];
        if (angle_out) angle_out[i] = ang;
        if (i >= cf.i_from)
            for (int j = 0; j < 3; ++j) {
                const double a = std::fabs(x.e[j]);
                sum_abs += a;
                if (a > max_abs) max_abs = a;
            }
        if (!(std::isfinite(qdd[0]) && std::isfinite(qdd[1]) && std::isfinite(qdd[2]))) {
            *step = i;
            return kNonfinite;
        }
        for (int j = 0; j < 3; ++j) {
            qd[j] = qd[j] + dt * qdd[j];
            q[j] = q[j] + dt * qd[j];
            dfm_prev[j] = dfm[j];
            qs_prev[j] = qdd[j];
        }
    }
    const int n_avg = 3 * (N - cf.i_from > 1 ? N - cf.i_from : 1);
    stats[0] = sum_abs / n_avg;
    stats[1] = max_abs;
    *step = N;
    return 0;
}

// Runs fn(b, work) for b < B on `threads` std::threads (≤ 0: every core), sets handed out one
// at a time (an atomic counter), one Work per thread.
template <typename Work, typename Fn>
void parallel_sets(int B, int threads, Fn fn) {
    int n = threads > 0 ? threads : int(std::thread::hardware_concurrency());
    if (n < 1) n = 1;
    if (n > B) n = B;
    std::atomic<int> next{0};
    auto worker = [&]() {
        std::vector<Work> work(1);
        for (int b; (b = next.fetch_add(1)) < B;) fn(b, work[0]);
    };
    std::vector<std::thread> pool;
    for (int k = 1; k < n; ++k) pool.emplace_back(worker);
    worker();
    for (auto& th : pool) th.join();
}

}  // namespace

extern "C" {

int anchor_lanes(void) { return kLanes; }
int anchor_threads(void) { return int(std::thread::hardware_concurrency()); }

// One PUMA run: status (−1: invalid kernel), *step, stats (mean |e|, max |e|), e_out (N, 3) and
// angle_out (N,) when not null.
int anchor_puma(const anchor_puma_config* cf, const anchor_puma_gains* gn, double* e_out,
                double* angle_out, double* stats, int* step) {
    std::vector<PumaWork> w(1);
    return run_puma(*cf, *gn, w[0], e_out, angle_out, stats, step);
}

// B PUMA runs over `threads` threads (≤ 0: every core): status_out (B,), stats_out (B, 2).
void anchor_puma_batch(const anchor_puma_config* cf, const anchor_puma_gains* gains, int B,
                       int threads, int* status_out, double* stats_out) {
    parallel_sets<PumaWork>(B, threads, [&](int b, PumaWork& w) {
        int step = 0;
        status_out[b] = run_puma(*cf, gains[b], w, nullptr, nullptr, stats_out + 2 * b, &step);
    });
}

// The motor loop's constants (one set: controller, kernel, plant, start).
struct anchor_motor_set {
    fpic_params params;   // the firmware law's (bindings.params_from_values)
    int kind, n;          // kernel (capi::make_kernel): 0 paper, 1 soe (a rates, b weights), 2 taps
    const double* a;
    const double* b;
    double plant[21];     // qemu_rig::MotorParams, field order
    double q0, qd0;
};

}  // extern "C"

namespace {

// The firmware's History (weights.hpp) with a host-speed weighted sum: once the window is full,
// the taps in two contiguous runs (no modulo per tap) and four partial sums added pairwise, as
// the PUMA sums above. Before that (count < H), the firmware's own sum.
template <typename T, std::size_t W>
struct FastHistory : fpic::History<T, W> {
    using Base = fpic::History<T, W>;
    void weighted_sum(const T (&c)[fpic::kMaxHistory], T (&out)[W]) const {
        const std::size_t n = this->n_weights, count = this->count;
        if (count < n) {
            Base::weighted_sum(c, out);
            return;
        }
        const std::size_t k = (count - 1) % fpic::kMaxHistory;  // newest slot
        T acc[4][W] = {};
        std::size_t l = 0;
        const std::size_t n1 = k + 1 < n ? k + 1 : n;  // ℓ ≤ k: slot k − ℓ
        for (; l + 4 <= n1; l += 4)
            for (std::size_t u = 0; u < 4; ++u)
                for (std::size_t j = 0; j < W; ++j) acc[u][j] += c[l + u] * this->buf[k - l - u][j];
        for (; l < n1; ++l)
            for (std::size_t j = 0; j < W; ++j) acc[0][j] += c[l] * this->buf[k - l][j];
        const std::size_t wrap = fpic::kMaxHistory + k;  // ℓ > k: slot kMaxHistory + k − ℓ
        for (; l + 4 <= n; l += 4)
            for (std::size_t u = 0; u < 4; ++u)
                for (std::size_t j = 0; j < W; ++j) acc[u][j] += c[l + u] * this->buf[wrap - l - u][j];
        for (; l < n; ++l)
            for (std::size_t j = 0; j < W; ++j) acc[0][j] += c[l] * this->buf[wrap - l][j];
        for (std::size_t j = 0; j < W; ++j) out[j] = (acc[0][j] + acc[1][j]) + (acc[2][j] + acc[3][j]);
    }
};

struct MotorWork {
    fpic::Controller<double, FastHistory<double, 2>> ctrl;
    fpic::Kernel kernel;
};

// One motor run over the nominal arrays (N,): e_out, pwm_out (N,) when not null; stats as PUMA.
int run_motor(const anchor_motor_set& s, int N, const double* q_nom, const double* qd_nom,
              const double* qdd_nom, double max_error, int i_from, MotorWork& w, double* e_out,
              double* pwm_out, double* stats, int* step) {
    if (!fpic::capi::make_kernel(s.kind, s.n, s.a, s.b, w.kernel)) return -1;
    if (!w.ctrl.configure(fpic::capi::convert<double>(s.params), &w.kernel)) return -1;
    const double* m = s.plant;
    const qemu_rig::MotorParams P{m[0],  m[1],  m[2],  m[3],  m[4],  m[5],  m[6],
                                  m[7],  m[8],  m[9],  m[10], m[11], m[12], m[13],
                                  m[14], m[15], m[16], m[17], m[18], m[19], m[20]};
    qemu_rig::MotorPlant plant(P);
    plant.configure(double(s.params.dt));
    plant.home(s.q0, s.qd0);
    double sum_abs = 0.0, max_abs = 0.0;
    for (int i = 0; i < N; ++i) {
        const double q = plant.q();
        const fpic::ControllerOutput<double> o = w.ctrl.step(q, q_nom[i], qd_nom[i], qdd_nom[i], i == 0);
        const double u = o.pwm;  // the identity model: Q = q̈^Def
        plant.integrate(u);
        const double e = q_nom[i] - q;
        if (e_out) e_out[i] = e;
        if (pwm_out) pwm_out[i] = u;
        if (i >= i_from) {
            sum_abs += std::fabs(e);
            if (std::fabs(e) > max_abs) max_abs = std::fabs(e);
        }
        int st = o.status & (kRExceeded | kNonfinite);
        if (!std::isfinite(plant.q() + plant.qd())) st |= kNonfinite;
        if (std::fabs(e) > max_error) st |= kDiverged;
        if (st) {
            *step = i;
            return st;
        }
    }
    stats[0] = sum_abs / (N - i_from > 1 ? N - i_from : 1);
    stats[1] = max_abs;
    *step = N;
    return 0;
}

}  // namespace

extern "C" {

int anchor_motor(const anchor_motor_set* s, int N, const double* q_nom, const double* qd_nom,
                 const double* qdd_nom, double max_error, int i_from, double* e_out,
                 double* pwm_out, double* stats, int* step) {
    std::vector<MotorWork> w(1);
    return run_motor(*s, N, q_nom, qd_nom, qdd_nom, max_error, i_from, w[0], e_out, pwm_out,
                     stats, step);
}

// B motor runs (sets[b]) over the same nominal arrays, `threads` threads (≤ 0: every core).
void anchor_motor_batch(const anchor_motor_set* sets, int B, int N, const double* q_nom,
                        const double* qd_nom, const double* qdd_nom, double max_error, int i_from,
                        int threads, int* status_out, double* stats_out) {
    parallel_sets<MotorWork>(B, threads, [&](int b, MotorWork& w) {
        int step = 0;
        status_out[b] = run_motor(sets[b], N, q_nom, qd_nom, qdd_nom, max_error, i_from, w,
                                  nullptr, nullptr, stats_out + 2 * b, &step);
    });
}

}  // extern "C"
