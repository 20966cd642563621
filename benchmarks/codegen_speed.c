/* Timing harness of benchmarks/codegen_speed.py: ns per call of the generated torque law, of casadi's raw
 * function, and of a hand-written Horner evaluation of the same law, in one run.
 *
 * Built with the generated folder on the include path and horner_data.h (written by the Python script: the
 * monomial coefficients in u = s - 1/2 of P^(m), the operator rows, gains). Inputs cycle through a table of
 * random samples so that nothing can be hoisted out of the loop; every output feeds a sum that is printed.
 */
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "flexsym_torque.h"
#include "flexsym_torque_casadi.h"
#include "horner_data.h"

#define TABLE 4096 /* power of two */

static double in[TABLE][6];

/* The same law by hand: P^(m) by Horner in w = u^2 (u = s - 1/2) with monomial coefficients, times u for the odd
 * ones (P - 1/2 is odd, the parity alternates with m), then the operator rows, friction, PD and the clip. */
__attribute__((noinline)) static void horner_law(const double *a, double *out) {
  double t = a[0], theta_i = a[1], theta_f = a[2], T = a[3], theta_c = a[4], dtheta_c = a[5];
  double s = t / T, sc = s < 0.0 ? 0.0 : (s > 1.0 ? 1.0 : s), u = sc - 0.5, w2 = u * u, dth = theta_f - theta_i;
  double y[HORNER_ORDERS], ref = 0.0, dref = 0.0, tau_d = 0.0, scale = dth, tau, ff;
  int inside = s >= 0.0 && s <= 1.0, m, k;
  for (m = 0; m < HORNER_ORDERS; ++m) {
    const double *c = horner_coeffs[m];
    double p = c[horner_len[m] - 1];
    for (k = horner_len[m] - 2; k >= 0; --k) p = p * w2 + c[k];
    if (horner_odd[m]) p *= u;
    if (m == 0) {
      y[0] = dth * (0.5 + p) + theta_i;
    } else {
      scale /= T;
      y[m] = inside ? p * scale : 0.0;
    }
  }
  for (m = 0; m < HORNER_ORDERS; ++m) {
    ref += row_theta_c[m] * y[m];
    dref += row_dtheta_c[m] * y[m];
    tau_d += row_tau[m] * y[m];
  }
  ff = tau_d + FRICTION_FS * ((dref > 0.0) - (dref < 0.0)) + FRICTION_FV * dref;
  tau = ff + GAIN_KP * (ref - theta_c) + GAIN_KD * (dref - dtheta_c);
  tau = tau > TORQUE_MAX ? TORQUE_MAX : (tau < -TORQUE_MAX ? -TORQUE_MAX : tau);
  out[0] = tau;
  out[1] = ff;
  out[2] = ref;
  out[3] = dref;
}

static double now(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

static int cmp(const void *a, const void *b) {
  double x = *(const double *)a, y = *(const double *)b;
  return (x > y) - (x < y);
}

int main(int argc, char **argv) {
  long calls = argc > 1 ? atol(argv[1]) : 1000000, k;
  int runs = argc > 2 ? atoi(argv[2]) : 9, r, method, i;
  double times[3][64], sink = 0.0, out[4];
  const char *names[3] = {"flexsym_torque_eval", "casadi_raw", "hand_horner"};
  unsigned long long seed = 12345;
  if (runs > 64) runs = 64;
  for (i = 0; i < TABLE; ++i) { /* t in [-0.1 T, 1.1 T], angles and joint state near the reference */
    int j;
    double rnd[6];
    for (j = 0; j < 6; ++j) {
      seed = seed * 6364136223846793005ULL + 1442695040888963407ULL;
      rnd[j] = (double)(seed >> 11) / 9007199254740992.0;
    }
    in[i][3] = 1.0 + 3.0 * rnd[3];
    in[i][0] = (-0.1 + 1.2 * rnd[0]) * in[i][3];
    in[i][1] = -1.0 + 2.0 * rnd[1];
    in[i][2] = in[i][1] + 4.0 * (rnd[2] - 0.5);
    in[i][4] = in[i][1] + (in[i][2] - in[i][1]) * rnd[4];
    in[i][5] = 2.0 * (rnd[5] - 0.5);
  }
  { /* the baseline must compute the same law: largest differences to the generated code over the table, apart
     * from samples where the two disagree on sgn(dtheta_c_ref) (tiny velocities next to s = 0 and s = 1, where
     * monomial Horner has lost its relative accuracy); those are counted */
    double d_ff = 0.0, d_ref = 0.0, hand[4];
    int flips = 0;
    for (i = 0; i < TABLE; ++i) {
      flexsym_torque_eval(in[i][0], in[i][1], in[i][2], in[i][3], in[i][4], in[i][5], out);
      horner_law(in[i], hand);
      if ((hand[3] > 0.0) - (hand[3] < 0.0) != (out[3] > 0.0) - (out[3] < 0.0)) {
        ++flips;
        continue;
      }
      if (fabs(hand[1] - out[1]) > d_ff) d_ff = fabs(hand[1] - out[1]);
      if (fabs(hand[2] - out[2]) > d_ref) d_ref = fabs(hand[2] - out[2]);
    }
    printf("{\"method\": \"agreement\", \"tau_ff\": %.3e, \"theta_c_ref\": %.3e, \"sign_flips\": %d, \"samples\": %d}\n",
           d_ff, d_ref, flips, TABLE);
  }
  for (r = 0; r < runs; ++r) {
    for (method = 0; method < 3; ++method) {
      double t0 = now();
      if (method == 0) {
        for (k = 0; k < calls; ++k) {
          const double *a = in[k & (TABLE - 1)];
          flexsym_torque_eval(a[0], a[1], a[2], a[3], a[4], a[5], out);
          sink += out[0] + out[2];
        }
      } else if (method == 1) {
        const casadi_real *arg[flexsym_torque_SZ_ARG];
        casadi_real *res[flexsym_torque_SZ_RES];
        casadi_int iw[flexsym_torque_SZ_IW + 1];
        casadi_real w[flexsym_torque_SZ_W + 1];
        for (i = 0; i < 4; ++i) res[i] = &out[i];
        for (k = 0; k < calls; ++k) {
          const double *a = in[k & (TABLE - 1)];
          for (i = 0; i < 6; ++i) arg[i] = &a[i];
          flexsym_torque(arg, res, iw, w, 0);
          sink += out[0] + out[2];
        }
      } else {
        for (k = 0; k < calls; ++k) {
          horner_law(in[k & (TABLE - 1)], out);
          sink += out[0] + out[2];
        }
      }
      times[method][r] = (now() - t0) / calls * 1e9;
    }
  }
  for (method = 0; method < 3; ++method) {
    qsort(times[method], runs, sizeof(double), cmp);
    printf("{\"method\": \"%s\", \"ns_median\": %.3f, \"ns_min\": %.3f, \"ns_max\": %.3f}\n", names[method],
           times[method][runs / 2], times[method][0], times[method][runs - 1]);
  }
  fprintf(stderr, "checksum %.17g\n", sink);
  return 0;
}
