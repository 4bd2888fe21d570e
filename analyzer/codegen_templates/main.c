/* Example program of the generated C package @PACKAGE@ (written by analyzer.codegen).
 *
 * @DESCRIPTION@
 *
 * It evaluates EVERY function of the package at inputs read from the command line and
 * prints every output as a dense matrix.
 *
 * Usage: ./example X0... [-- X1... [-- X2 ...]]
 *   The numbers are split into segments by the separator "--". Segment k holds the
 *   nonzeros (column-major) of input k of every function that has an input k: segment 0
 *   is the first input (e.g. q, nq numbers) and is required; a later segment that is not
 *   given means zeros for that input (e.g. dq = 0 when only q is given).
 *
 * Output, for each function and each of its outputs, in package order:
 *   a line "<function> <output> <rows> <cols>", then <rows> lines of <cols> numbers
 *   separated by one space, printed with %.17g (round-trips a double exactly).
 * Errors go to stderr; the exit status is 0 on success, 1 if an evaluation failed and 2
 * on a bad command line.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "@PACKAGE@.h"

/* The generated API of one function (see README.md). */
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
  const char* (*name_in)(casadi_int i);
  const char* (*name_out)(casadi_int i);
  const casadi_int* (*sparsity_in)(casadi_int i);
  const casadi_int* (*sparsity_out)(casadi_int i);
  int (*work)(casadi_int* sz_arg, casadi_int* sz_res, casadi_int* sz_iw, casadi_int* sz_w);
} ex_function;

#define EX_ENTRY(F)                                                                      \
  {                                                                                      \
    #F, F, F##_checkout, F##_release, F##_incref, F##_decref, F##_n_in, F##_n_out,       \
        F##_name_in, F##_name_out, F##_sparsity_in, F##_sparsity_out, F##_work           \
  }

static const ex_function ex_functions[] = {
@FUNCTION_TABLE@
};
#define EX_N_FUNCTIONS ((int)(sizeof(ex_functions) / sizeof(ex_functions[0])))

/* One segment of the command line: the numbers given for input k. */
typedef struct {
  casadi_int count;
  const casadi_real* values;
} ex_segment;

/* calloc that never returns NULL for a zero size; exits on out-of-memory. */
static void* ex_calloc(casadi_int n, size_t size) {
  void* p = calloc(n > 0 ? (size_t)n : 1, size);
  if (p == NULL) {
    fprintf(stderr, "out of memory\n");
    exit(1);
  }
  return p;
}

/* CasADi's compressed column storage: {nrow, ncol, colind[ncol+1], row[nnz]}, or the
 * short form {nrow, ncol, 1} for a dense pattern (a regular colind[0] is always 0). */
static int ex_is_dense(const casadi_int* sp) { return sp[2] == 1; }

static casadi_int ex_nnz(const casadi_int* sp) {
  return ex_is_dense(sp) ? sp[0] * sp[1] : sp[2 + sp[1]];
}

/* Scatter the nonzeros nz of pattern sp into the column-major dense array out. */
static void ex_densify(const casadi_int* sp, const casadi_real* nz, casadi_real* out) {
  casadi_int nrow = sp[0], ncol = sp[1], j, k;
  const casadi_int* colind = sp + 2;
  const casadi_int* row = sp + 3 + ncol;
  if (ex_is_dense(sp)) {
    for (k = 0; k < nrow * ncol; ++k) out[k] = nz[k];
    return;
  }
  for (k = 0; k < nrow * ncol; ++k) out[k] = 0;
  for (j = 0; j < ncol; ++j) {
    for (k = colind[j]; k < colind[j + 1]; ++k) out[row[k] + j * nrow] = nz[k];
  }
}

static void ex_print(const char* function, const char* output, const casadi_int* sp,
                     const casadi_real* nz, casadi_real* dense) {
  casadi_int nrow = sp[0], ncol = sp[1], i, j;
  ex_densify(sp, nz, dense);
  printf("%s %s %lld %lld\n", function, output, (long long)nrow, (long long)ncol);
  for (i = 0; i < nrow; ++i) {
    for (j = 0; j < ncol; ++j) printf("%s%.17g", j ? " " : "", (double)dense[i + j * nrow]);
    printf("\n");
  }
}

static void ex_usage(const char* program) {
  int f;
  casadi_int i;
  fprintf(stderr, "usage: %s X0... [-- X1... [-- X2 ...]]\n", program);
  fprintf(stderr, "segment k = nonzeros of input k; missing segments after the first = 0\n");
  for (f = 0; f < EX_N_FUNCTIONS; ++f) {
    const ex_function* fn = &ex_functions[f];
    fprintf(stderr, "  %s(", fn->name);
    for (i = 0; i < fn->n_in(); ++i) {
      fprintf(stderr, "%s%s[%lld]", i ? ", " : "", fn->name_in(i),
              (long long)ex_nnz(fn->sparsity_in(i)));
    }
    fprintf(stderr, ")\n");
  }
}

/* 0 if every given segment has as many values as the input of fn it feeds, else 2. */
static int ex_check(const ex_function* fn, const ex_segment* segments, int n_segments) {
  casadi_int i;
  for (i = 0; i < fn->n_in() && i < n_segments; ++i) {
    casadi_int nnz = ex_nnz(fn->sparsity_in(i));
    if (segments[i].count != nnz) {
      fprintf(stderr, "%s: input %lld (%s) needs %lld numbers, got %lld\n", fn->name,
              (long long)i, fn->name_in(i), (long long)nnz, (long long)segments[i].count);
      return 2;
    }
  }
  return 0;
}

/* Evaluate one function at the (checked) segments and print its outputs; 0 on success,
 * 1 if the evaluation failed. */
static int ex_evaluate(const ex_function* fn, const ex_segment* segments, int n_segments) {
  casadi_int sz_arg, sz_res, sz_iw, sz_w, i, k, n_in, n_out, nz_in = 0, nz_out = 0;
  casadi_int dense_max = 0;
  const casadi_real** arg;
  casadi_real **res, *in, *out, *w, *dense;
  casadi_int* iw;
  int mem, flag = 0;

  n_in = fn->n_in();
  n_out = fn->n_out();
  for (i = 0; i < n_in; ++i) nz_in += ex_nnz(fn->sparsity_in(i));
  for (i = 0; i < n_out; ++i) {
    const casadi_int* sp = fn->sparsity_out(i);
    nz_out += ex_nnz(sp);
    if (sp[0] * sp[1] > dense_max) dense_max = sp[0] * sp[1];
  }

  /* Work arrays: sizes from the *_work function; arg/res hold at least n_in/n_out
   * pointers (a function may use the rest internally). */
  if (fn->work(&sz_arg, &sz_res, &sz_iw, &sz_w)) {
    fprintf(stderr, "%s: work size query failed\n", fn->name);
    return 1;
  }
  arg = ex_calloc(sz_arg, sizeof(*arg));
  res = ex_calloc(sz_res, sizeof(*res));
  iw = ex_calloc(sz_iw, sizeof(*iw));
  w = ex_calloc(sz_w, sizeof(*w));
  in = ex_calloc(nz_in, sizeof(*in));   /* zeros: the inputs without a segment */
  out = ex_calloc(nz_out, sizeof(*out));
  dense = ex_calloc(dense_max, sizeof(*dense));

  for (i = 0, k = 0; i < n_in; ++i) {
    casadi_int nnz = ex_nnz(fn->sparsity_in(i));
    if (i < n_segments) memcpy(in + k, segments[i].values, (size_t)nnz * sizeof(*in));
    arg[i] = in + k;
    k += nnz;
  }
  for (i = 0, k = 0; i < n_out; ++i) {
    res[i] = out + k;
    k += ex_nnz(fn->sparsity_out(i));
  }

  /* incref/decref bracket the use of the function (they initialise and free any
   * dependencies); checkout gives this caller its own memory slot (thread safety). */
  fn->incref();
  mem = fn->checkout();
  if (mem < 0) {
    fprintf(stderr, "%s: checkout failed\n", fn->name);
    flag = 1;
  } else {
    if (fn->eval(arg, res, iw, w, mem)) {
      fprintf(stderr, "%s: evaluation failed\n", fn->name);
      flag = 1;
    }
    fn->release(mem);
  }
  fn->decref();

  if (flag == 0) {
    for (i = 0; i < n_out; ++i) {
      ex_print(fn->name, fn->name_out(i), fn->sparsity_out(i), res[i], dense);
    }
  }
  free(arg);
  free(res);
  free(iw);
  free(w);
  free(in);
  free(out);
  free(dense);
  return flag;
}

int main(int argc, char** argv) {
  ex_segment* segments;
  casadi_real* numbers;
  int a, f, n_segments = 1, status = 0;
  casadi_int n = 0, max_in = 0;

  if (argc > 1 && (strcmp(argv[1], "-h") == 0 || strcmp(argv[1], "--help") == 0)) {
    ex_usage(argv[0]);
    return 0;
  }
  numbers = ex_calloc(argc, sizeof(*numbers));
  segments = ex_calloc(argc, sizeof(*segments));
  segments[0].values = numbers;
  for (a = 1; a < argc; ++a) {
    char* end;
    if (strcmp(argv[a], "--") == 0) {
      segments[n_segments].values = numbers + n;
      ++n_segments;
      continue;
    }
    numbers[n] = (casadi_real)strtod(argv[a], &end);
    if (end == argv[a] || *end != '\0') {
      fprintf(stderr, "not a number: '%s'\n", argv[a]);
      ex_usage(argv[0]);
      free(numbers);
      free(segments);
      return 2;
    }
    ++n;
    ++segments[n_segments - 1].count;
  }
  /* Check every function before evaluating any, so a bad command line prints nothing
   * on stdout. */
  for (f = 0; f < EX_N_FUNCTIONS && status == 0; ++f) {
    status = ex_check(&ex_functions[f], segments, n_segments);
    if (ex_functions[f].n_in() > max_in) max_in = ex_functions[f].n_in();
  }
  if (status == 0 && n_segments > max_in && n_segments > 1) {
    fprintf(stderr, "%d segments given, but no function has more than %lld inputs\n",
            n_segments, (long long)max_in);
    status = 2;
  }
  if (status != 0) ex_usage(argv[0]);
  for (f = 0; f < EX_N_FUNCTIONS && status == 0; ++f) {
    status = ex_evaluate(&ex_functions[f], segments, n_segments);
  }
  free(numbers);
  free(segments);
  return status;
}
