/* The co-simulation master's stepping loop in C; cosim/master/native.py drives it.
 *
 * Python compiles a diagram into a flat array of ops that hold raw pointers
 * into the blocks' numpy buffers, the FMUs' fmi2Component and the functions
 * fmpy loaded.  cosim_run executes steps k0 <= k < k1 of that program with no
 * allocation and no Python in between.
 *
 * Each op does the floating-point operations of the same op in the Python
 * executor (cosim/master/program.py), in the same order, so both give the same bits.  That is why this file
 * must be built with -ffp-contract=off (numpy multiplies, then adds; a fused
 * multiply-add rounds once) and why the state-space product calls numpy's own
 * cblas_dgemv instead of a loop of ours (BLAS sums in its own order).
 */
#include <math.h>
#include <stdint.h>
#include <string.h>

#include "fmi2FunctionTypes.h"
#include "rotation.h" /* fmu/glue: the one C definition of (6.14) */

#if defined(_WIN32)
#define EXPORT __declspec(dllexport)
#else
#define EXPORT __attribute__((visibility("default")))
#endif

/* The op kinds, listed once: the enum below and cosim_op_kinds() (which
 * cosim/master/native.py reads) are made from this list.  Each comment says what the
 * op does with the fields of Op. */
#define OP_KINDS(X)                                                                        \
    X(COPY)     /* dst[i] = src[i] for i < n */                                            \
    X(AFFINE)   /* dst[i] = src[i] * a[i] + b[i]: a mapped port's scale and offset */       \
    X(SET_REAL) /* fn = fmi2SetReal(c, vr, n, src) */                                      \
    X(GET_REAL) /* fn = fmi2GetReal(c, vr, n, dst) */                                      \
    X(DO_STEP)  /* fn = fmi2DoStep(c, t0 + k h, h, fmi2True) */                            \
    X(GEMV64)   /* dst = a src, a of rows x n, row-major: fn = cblas_dgemv, 64-bit ints */  \
    X(GEMV32)   /* the same with 32-bit ints */                                            \
    X(TABLE)    /* dst[i] = src[(k - k0) stride + i]: this chunk's row of a SignalBlock */  \
    X(RECORD)   /* dst[(k - k0) stride + i] = src[i]: outputs into the chunk's row */       \
    X(ROTATION) /* (6.14): dst = rotation by src[2] + src[3] of (src[0], src[1]) */     \
    X(CALL)     /* fn = call(k): a block's work written in Python, a ctypes callback */

#define OP_ENUM(name) OP_##name,
#define OP_NAME(name) #name " "
enum { OP_KINDS(OP_ENUM) };

/* One op; cosim/master/native.py mirrors this layout in a ctypes.Structure. */
typedef struct {
    int32_t kind;
    int32_t n;
    int64_t rows;
    int64_t stride;
    double *dst;
    const double *src;
    const double *a;
    const double *b;
    const fmi2ValueReference *vr;
    fmi2Component c;
    void *fn;
    double t0; /* DO_STEP: the run's start time [s] */
} Op;

/* The op kinds' names in their order, separated by spaces, and the size of Op
 * [bytes]: cosim/master/native.py takes its op numbers from here and checks its Op. */
EXPORT const char *cosim_op_kinds(void) { return OP_KINDS(OP_NAME); }
EXPORT int64_t cosim_op_size(void) { return (int64_t)sizeof(Op); }

/* CBLAS enum values (cblas.h), so that no BLAS header is needed. */
enum { CBLAS_ROW_MAJOR = 101, CBLAS_NO_TRANS = 111 };

typedef void dgemv64(int, int, int64_t, int64_t, double, const double *, int64_t,
                     const double *, int64_t, double, double *, int64_t);
typedef void dgemv32(int, int, int32_t, int32_t, double, const double *, int32_t,
                     const double *, int32_t, double, double *, int32_t);

/* A CALL op's function: the Python work of step k (ctypes takes the GIL for it);
 * it returns fmi2OK, or fmi2Error once Python raised, which stops the run. */
typedef int32_t call_fn(int64_t k);

/* numpy.dot(M, z, out=w) for a C-contiguous M calls exactly this. */
static void gemv(const Op *op) {
    if (op->kind == OP_GEMV64)
        ((dgemv64 *)op->fn)(CBLAS_ROW_MAJOR, CBLAS_NO_TRANS, op->rows, op->n, 1.0, op->a, op->n,
                            op->src, 1, 0.0, op->dst, 1);
    else
        ((dgemv32 *)op->fn)(CBLAS_ROW_MAJOR, CBLAS_NO_TRANS, (int32_t)op->rows, op->n, 1.0,
                            op->a, op->n, op->src, 1, 0.0, op->dst, 1);
}

/* The Python block's rotate(), from the one C definition of (6.14). */
static void rotation(const Op *op) {
    rotate_614(op->src[0], op->src[1], op->src[2], op->src[3], &op->dst[0], &op->dst[1]);
}

/* Runs one op at step k of the chunk that starts at k0; returns its FMI status
 * (fmi2OK for the others). */
static fmi2Status run_op(const Op *op, int64_t k, int64_t k0, double h) {
    switch (op->kind) {
    case OP_COPY:
        memcpy(op->dst, op->src, (size_t)op->n * sizeof(double));
        break;
    case OP_AFFINE:
        for (int32_t i = 0; i < op->n; i++) {
            op->dst[i] = op->src[i] * op->a[i];
            op->dst[i] += op->b[i];
        }
        break;
    case OP_SET_REAL:
        return ((fmi2SetRealTYPE *)op->fn)(op->c, op->vr, (size_t)op->n, op->src);
    case OP_GET_REAL:
        return ((fmi2GetRealTYPE *)op->fn)(op->c, op->vr, (size_t)op->n, op->dst);
    case OP_DO_STEP:
        return ((fmi2DoStepTYPE *)op->fn)(op->c, op->t0 + (double)k * h, h, fmi2True);
    case OP_GEMV64:
    case OP_GEMV32:
        gemv(op);
        break;
    case OP_TABLE:
        memcpy(op->dst, op->src + (k - k0) * op->stride, (size_t)op->n * sizeof(double));
        break;
    case OP_RECORD:
        memcpy(op->dst + (k - k0) * op->stride, op->src, (size_t)op->n * sizeof(double));
        break;
    case OP_ROTATION:
        rotation(op);
        break;
    case OP_CALL:
        return (fmi2Status)((call_fn *)op->fn)(k);
    }
    return fmi2OK;
}

/* Steps k0 <= k < k1, one chunk: ops[0 .. n_output) every step (outputs, copies,
 * the record), ops[n_output .. n_ops) too while k < n_steps (the advance).  The
 * chunk's buffers (signal tables, recorded values) hold steps k0 .. k1 - 1 as rows
 * 0 .. k1 - k0 - 1.
 *
 * Returns -1 after the last step, or the index of the op whose FMI call
 * returned a status above fmi2Warning, with that step and status in *k_failed
 * and *status: the run stops there, as the Python loop does.
 */
EXPORT int64_t cosim_run(const Op *ops, int64_t n_ops, int64_t n_output, int64_t k0,
                         int64_t k1, int64_t n_steps, double h, int64_t *k_failed,
                         int32_t *status) {
    for (int64_t k = k0; k < k1; k++) {
        const int64_t end = k < n_steps ? n_ops : n_output;
        for (int64_t i = 0; i < end; i++) {
            const fmi2Status s = run_op(&ops[i], k, k0, h);
            if (s > fmi2Warning) {
                *k_failed = k;
                *status = (int32_t)s;
                return i;
            }
        }
    }
    return -1;
}
