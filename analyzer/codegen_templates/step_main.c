/* Open-loop run of a case's controller steps (written by analyzer.codegen).
 *
 * @DESCRIPTION@
 *
 * The schedule table (default ./schedule.bin, see @PACKAGE@_case.h for its format) gives,
 * for every control step, which step function (plan) runs, its weights (beta, partial
 * activations) and the task parameters p (targets). The state is held at the case's
 * initial q, dq (open loop). Every call is timed alone with clock_gettime(CLOCK_MONOTONIC).
 *
 * Usage: ./example [SCHEDULE] [-r REPEAT] [-q]
 *   -r REPEAT  run the whole schedule REPEAT times (default 1); per-step lines are printed
 *              for the last repetition only, the summary counts every call.
 *   -q         print the summary only.
 *
 * Output (stdout):
 *   "step <k> plan <j> ns <time> command <c_1> ... <c_nq>"   one line per control step
 *   "summary plan <j> function <name> qps <n> calls <N> median_ns <x> p90_ns <x> p99_ns <x>
 *    max_ns <x>"   one line per plan that ran (nearest-rank percentiles)
 * Numbers are printed with %.17g (a double reads back exactly). Exit status: 0 on
 * success, 1 if an evaluation failed, 2 on a bad command line or schedule file.
 */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "@PACKAGE@.h"
#include "@PACKAGE@_case.h"

/* The generated API of one step function (see README.md). */
typedef struct {
  const char* name;
  int (*eval)(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w,
              int mem);
  int (*checkout)(void);
  void (*release)(int mem);
  void (*incref)(void);
  void (*decref)(void);
  casadi_int (*n_in)(void);
  casadi_int (*n_out)(void);
  const casadi_int* (*sparsity_out)(casadi_int i);
  int (*work)(casadi_int* sz_arg, casadi_int* sz_res, casadi_int* sz_iw, casadi_int* sz_w);
} st_function;

#define ST_ENTRY(F)                                                                      \
  {                                                                                      \
    #F, F, F##_checkout, F##_release, F##_incref, F##_decref, F##_n_in, F##_n_out,       \
        F##_sparsity_out, F##_work                                                       \
  }

static const st_function st_functions[STEP_N_PLANS] = {
@FUNCTION_TABLE@
};

/* One plan ready to run: its work arrays, output buffers and memory slot. */
typedef struct {
  const casadi_real** arg;
  casadi_real** res;
  casadi_int* iw;
  casadi_real* w;
  casadi_real* out;
  int mem;
  long long* times; /* ns of every call of this plan */
  long long calls;
} st_plan;

static void* st_calloc(size_t n, size_t size) {
  void* p = calloc(n > 0 ? n : 1, size);
  if (p == NULL) {
    fprintf(stderr, "out of memory\n");
    exit(1);
  }
  return p;
}

static casadi_int st_nnz(const casadi_int* sp) {
  return sp[2] == 1 ? sp[0] * sp[1] : sp[2 + sp[1]];
}

/* Work arrays and output buffers of plan j; inputs are set per call. 0 on success. */
static int st_open(int j, st_plan* plan, long long max_calls) {
  const st_function* fn = &st_functions[j];
  casadi_int sz_arg, sz_res, sz_iw, sz_w, i, k, nz_out = 0;
  if (fn->work(&sz_arg, &sz_res, &sz_iw, &sz_w)) return 1;
  plan->arg = st_calloc((size_t)sz_arg, sizeof(*plan->arg));
  plan->res = st_calloc((size_t)sz_res, sizeof(*plan->res));
  plan->iw = st_calloc((size_t)sz_iw, sizeof(*plan->iw));
  plan->w = st_calloc((size_t)sz_w, sizeof(*plan->w));
  for (i = 0; i < fn->n_out(); ++i) nz_out += st_nnz(fn->sparsity_out(i));
  plan->out = st_calloc((size_t)nz_out, sizeof(*plan->out));
  for (i = 0, k = 0; i < fn->n_out(); ++i) {
    plan->res[i] = plan->out + k;
    k += st_nnz(fn->sparsity_out(i));
  }
  plan->times = st_calloc((size_t)max_calls, sizeof(*plan->times));
  plan->calls = 0;
  fn->incref();
  plan->mem = fn->checkout();
  return plan->mem < 0;
}

static void st_close(int j, st_plan* plan) {
  const st_function* fn = &st_functions[j];
  fn->release(plan->mem);
  fn->decref();
  free(plan->arg);
  free(plan->res);
  free(plan->iw);
  free(plan->w);
  free(plan->out);
  free(plan->times);
}

static int st_compare(const void* a, const void* b) {
  long long x = *(const long long*)a, y = *(const long long*)b;
  return (x > y) - (x < y);
}

/* Nearest-rank percentile q in [0, 1] of n sorted values. */
static long long st_percentile(const long long* sorted, long long n, double q) {
  return sorted[(long long)(q * (double)(n - 1) + 0.5)];
}

/* The schedule file: a header of STEP_FILE_HEADER doubles, then rows (see the case
 * header). Returns the rows (caller frees) and their number, or NULL on error. */
static double* st_read(const char* path, long long* n_rows) {
  FILE* f = fopen(path, "rb");
  double header[STEP_FILE_HEADER];
  double* rows;
  long long r;
  if (f == NULL) {
    fprintf(stderr, "%s: cannot open the schedule file\n", path);
    return NULL;
  }
  if (fread(header, sizeof(double), STEP_FILE_HEADER, f) != STEP_FILE_HEADER ||
      header[1] != STEP_ROW_WIDTH || header[2] != STEP_NQ || header[3] != STEP_N_PARAMS) {
    fprintf(stderr, "%s: not a schedule of this package (row width %d, nq %d, p %d)\n", path,
            STEP_ROW_WIDTH, STEP_NQ, STEP_N_PARAMS);
    fclose(f);
    return NULL;
  }
  *n_rows = (long long)header[0];
  rows = st_calloc((size_t)(*n_rows * STEP_ROW_WIDTH), sizeof(double));
  if (fread(rows, sizeof(double), (size_t)(*n_rows * STEP_ROW_WIDTH), f) !=
      (size_t)(*n_rows * STEP_ROW_WIDTH)) {
    fprintf(stderr, "%s: truncated schedule file\n", path);
    free(rows);
    fclose(f);
    return NULL;
  }
  fclose(f);
  for (r = 0; r < *n_rows; ++r) {
    int plan = (int)rows[r * STEP_ROW_WIDTH + 1];
    if (plan < 0 || plan >= STEP_N_PLANS || rows[r * STEP_ROW_WIDTH] < 1) {
      fprintf(stderr, "%s: row %lld: bad plan or repeat count\n", path, r);
      free(rows);
      return NULL;
    }
  }
  return rows;
}

int main(int argc, char** argv) {
  const char* path = "schedule.bin";
  long long n_rows, r, c, k, repeat = 1;
  int a, j, quiet = 0, status = 0;
  double* rows;
  st_plan plans[STEP_N_PLANS];
  int opened[STEP_N_PLANS] = {0};
  long long calls[STEP_N_PLANS] = {0}; /* control steps of each plan in the schedule */

  for (a = 1; a < argc; ++a) {
    if (strcmp(argv[a], "-q") == 0) {
      quiet = 1;
    } else if (strcmp(argv[a], "-r") == 0 && a + 1 < argc) {
      repeat = atoll(argv[++a]);
    } else if (argv[a][0] != '-') {
      path = argv[a];
    } else {
      fprintf(stderr, "usage: %s [SCHEDULE] [-r REPEAT] [-q]\n", argv[0]);
      return 2;
    }
  }
  if (repeat < 1) {
    fprintf(stderr, "-r: expected a positive repeat count\n");
    return 2;
  }
  rows = st_read(path, &n_rows);
  if (rows == NULL) return 2;

  for (r = 0; r < n_rows; ++r) {
    j = (int)rows[r * STEP_ROW_WIDTH + 1];
    opened[j] = 1;
    calls[j] += (long long)rows[r * STEP_ROW_WIDTH];
  }
  for (j = 0; j < STEP_N_PLANS; ++j) {
    if (opened[j] && st_open(j, &plans[j], calls[j] * repeat)) {
      fprintf(stderr, "%s: work size query or checkout failed\n", st_functions[j].name);
      return 1;
    }
  }

  for (c = 0; c < repeat && status == 0; ++c) {
    for (r = 0, k = 0; r < n_rows && status == 0; ++r) {
      const double* row = rows + r * STEP_ROW_WIDTH;
      int plan = (int)row[1];
      st_plan* p = &plans[plan];
      long long i, n = (long long)row[0];
      p->arg[0] = step_q0;
      p->arg[1] = step_dq0;
      p->arg[2] = row + 2 + STEP_N_WEIGHTS_MAX;
      p->arg[3] = row + 2;
      for (i = 0; i < n; ++i, ++k) {
        struct timespec t0, t1;
        long long ns;
        clock_gettime(CLOCK_MONOTONIC, &t0);
        if (st_functions[plan].eval(p->arg, p->res, p->iw, p->w, p->mem)) {
          fprintf(stderr, "%s: evaluation failed at step %lld\n", st_functions[plan].name, k);
          status = 1;
          break;
        }
        clock_gettime(CLOCK_MONOTONIC, &t1);
        ns = (long long)(t1.tv_sec - t0.tv_sec) * 1000000000LL + (t1.tv_nsec - t0.tv_nsec);
        p->times[p->calls++] = ns;
        if (!quiet && c == repeat - 1) {
          int q;
          printf("step %lld plan %d ns %lld command", k, plan, ns);
          for (q = 0; q < STEP_NQ; ++q) printf(" %.17g", (double)p->res[STEP_OUT_COMMAND][q]);
          printf("\n");
        }
      }
    }
  }

  for (j = 0; j < STEP_N_PLANS && status == 0; ++j) {
    st_plan* p = &plans[j];
    if (!opened[j] || p->calls == 0) continue;
    qsort(p->times, (size_t)p->calls, sizeof(*p->times), st_compare);
    printf("summary plan %d function %s qps %d calls %lld median_ns %lld p90_ns %lld p99_ns %lld "
           "max_ns %lld\n",
           j, st_functions[j].name, step_qps[j], p->calls, st_percentile(p->times, p->calls, 0.5),
           st_percentile(p->times, p->calls, 0.9), st_percentile(p->times, p->calls, 0.99),
           p->times[p->calls - 1]);
  }
  for (j = 0; j < STEP_N_PLANS; ++j) {
    if (opened[j]) st_close(j, &plans[j]);
  }
  free(rows);
  return status;
}
