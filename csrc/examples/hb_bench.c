/* C timing loop of the embedded step, and a heap-allocation count.
 *
 *   hb_bench STATES.bin [CALLS] [VARIANT]
 *
 * Runs <m>_hb_step over the recorded closed-loop states (tests/c/fixtures.py states), cycling
 * through them, CALLS times (default 10000) after a warm-up, timing each call with
 * clock_gettime(CLOCK_MONOTONIC). Prints one JSON object: median, p95, p99 and max [us], the
 * statuses, and the heap allocations made during the timed calls, counted by interposing malloc,
 * calloc, realloc and the aligned allocators in this executable (the library's calls resolve to
 * them); then the same count over 100 calls of one analysis wrapper of the CasADi API on a
 * checked-out memory slot. Exit 1 if any step or any of those calls allocated. */
#define _GNU_SOURCE
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "hb_model.h"

/* ---- allocation counter (glibc's own allocator underneath) */
extern void* __libc_malloc(size_t);
extern void* __libc_calloc(size_t, size_t);
extern void* __libc_realloc(void*, size_t);
extern void* __libc_memalign(size_t, size_t);
static volatile long g_allocs = 0;
void* malloc(size_t n) { ++g_allocs; return __libc_malloc(n); }
void* calloc(size_t a, size_t b) { ++g_allocs; return __libc_calloc(a, b); }
void* realloc(void* p, size_t n) { ++g_allocs; return __libc_realloc(p, n); }
void* memalign(size_t a, size_t n) { ++g_allocs; return __libc_memalign(a, n); }
void* aligned_alloc(size_t a, size_t n) { ++g_allocs; return __libc_memalign(a, n); }
int posix_memalign(void** p, size_t a, size_t n) {
  ++g_allocs;
  *p = __libc_memalign(a, n);
  return *p ? 0 : 12;
}

static double now_us(void) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return 1e6 * (double)t.tv_sec + 1e-3 * (double)t.tv_nsec;
}

static int cmp(const void* a, const void* b) {
  const double x = *(const double*)a, y = *(const double*)b;
  return (x > y) - (x < y);
}

int main(int argc, char** argv) {
  if (argc < 2) {
    fprintf(stderr, "usage: hb_bench STATES.bin [CALLS] [VARIANT]\n");
    return 2;
  }
  const long calls = argc > 2 ? atol(argv[2]) : 10000;
  const int variant = argc > 3 ? atoi(argv[3]) : 0;
  FILE* f = fopen(argv[1], "rb");
  int64_t hdr[6];
  if (!f || fread(hdr, 8, 6, f) != 6 || hdr[0] != 0x48425354 || hdr[1] != HB_NQ || hdr[2] != HB_NV ||
      hdr[3] != HB_REF_SIZE || hdr[4] < 1 || calls < 1) {
    fprintf(stderr, "%s is not a states file of this model, or CALLS < 1\n", argv[1]);
    return 2;
  }
  const long n = (long)hdr[4];
  const size_t row = HB_NQ + HB_NV + HB_REF_SIZE;
  double* states = (double*)malloc(sizeof(double) * row * (size_t)n);
  double* t = (double*)malloc(sizeof(double) * (size_t)calls);
  if (!states || !t || fread(states, sizeof(double) * row, (size_t)n, f) != (size_t)n) {
    fprintf(stderr, "truncated states file\n");
    return 2;
  }
  fclose(f);
  void* ctx = HB_SYM(hb_alloc)();
  if (!ctx || HB_SYM(hb_set_variant)(ctx, variant)) return 2;
  static double out[HB_STEP_SIZE];
  long counts[HB_N_STATUSES] = {0};
  for (long k = 0; k < (n < 200 ? n : 200); ++k) {  /* warm-up: caches, first (cold) QP */
    const double* s = states + row * (size_t)k;
    HB_SYM(hb_step)(ctx, s, s + HB_NQ, s + HB_NQ + HB_NV, out);
  }
  const long allocs0 = g_allocs;
  for (long i = 0; i < calls; ++i) {
    const double* s = states + row * (size_t)(i % n);
    const double t0 = now_us();
    const int st = HB_SYM(hb_step)(ctx, s, s + HB_NQ, s + HB_NQ + HB_NV, out);
    t[i] = now_us() - t0;
    if (st >= 0 && st < HB_N_STATUSES) counts[st] += 1;
  }
  const long allocs = g_allocs - allocs0;
  HB_SYM(hb_free)(ctx);
  long api_allocs = 0;
#ifdef HB_API_PROBE
  { /* an analysis wrapper of the CasADi API on a checked-out memory slot: its context is the
       slot's, so calls allocate nothing (a call with mem 0 would allocate a context each) */
    static double lambda[HB_NV * HB_NV];
    const double* arg[1] = {states};
    double* res[HB_API_PROBE_N_OUT] = {0};
    res[HB_API_PROBE_N_OUT - 1] = lambda;
    const int mem = HB_API_PROBE_CHECKOUT();
    HB_API_PROBE(arg, res, NULL, NULL, mem);
    const long a0 = g_allocs;
    for (int i = 0; i < 100; ++i) HB_API_PROBE(arg, res, NULL, NULL, mem);
    api_allocs = mem > 0 ? g_allocs - a0 : 0;
    HB_API_PROBE_RELEASE(mem);
  }
#endif
  qsort(t, (size_t)calls, sizeof(double), cmp);
  printf("{\"calls\": %ld, \"states\": %ld, \"variant\": %d, \"median_us\": %.3f, \"p95_us\": %.3f, "
         "\"p99_us\": %.3f, \"max_us\": %.3f, \"heap_allocations\": %ld, \"api_heap_allocations\": %ld, "
         "\"statuses\": {",
         calls, n, variant, t[calls / 2], t[(calls * 95) / 100], t[(calls * 99) / 100], t[calls - 1], allocs,
         api_allocs);
  for (int k = 0; k < HB_N_STATUSES; ++k)
    printf("%s\"%s\": %ld", k ? ", " : "", HB_SYM(hb_status_name)(k), counts[k]);
  printf("}}\n");
  free(states);
  free(t);
  return (allocs || api_allocs) ? 1 : 0;
}
