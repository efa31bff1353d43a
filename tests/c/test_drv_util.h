/* Minimal checks for the driver and host-port unit tests: each failed check
 * prints file:line and the values, and the binary exits 1 at the end. */
#ifndef TEST_DRV_UTIL_H
#define TEST_DRV_UTIL_H

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>

static int g_failures;
static int g_checks;

#define CHECK(c)                                                                  \
    do {                                                                          \
        g_checks++;                                                               \
        if (!(c)) {                                                               \
            g_failures++;                                                         \
            fprintf(stderr, "%s:%d: CHECK(%s) failed\n", __FILE__, __LINE__, #c); \
        }                                                                         \
    } while (0)

#define CHECK_EQ(a, b)                                                                       \
    do {                                                                                     \
        long long va_ = (long long)(a), vb_ = (long long)(b);                                \
        g_checks++;                                                                          \
        if (va_ != vb_) {                                                                    \
            g_failures++;                                                                    \
            fprintf(stderr, "%s:%d: %s == %s failed: %lld != %lld\n", __FILE__, __LINE__, #a, \
                    #b, va_, vb_);                                                           \
        }                                                                                    \
    } while (0)

#define CHECK_NEAR(a, b, tol)                                                                     \
    do {                                                                                          \
        double va_ = (double)(a), vb_ = (double)(b);                                              \
        g_checks++;                                                                               \
        if (!(fabs(va_ - vb_) <= (double)(tol))) {                                                \
            g_failures++;                                                                         \
            fprintf(stderr, "%s:%d: %s ~= %s failed: %.9g vs %.9g (tol %g)\n", __FILE__, __LINE__, \
                    #a, #b, va_, vb_, (double)(tol));                                             \
        }                                                                                         \
    } while (0)

#define RUN(fn)                          \
    do {                                 \
        int before_ = g_failures;        \
        fn();                            \
        printf("%s %s\n", g_failures == before_ ? "ok  " : "FAIL", #fn); \
    } while (0)

static inline int test_summary(const char *name)
{
    printf("%s: %d checks, %d failed\n", name, g_checks, g_failures);
    return g_failures == 0 ? 0 : 1;
}

#endif
