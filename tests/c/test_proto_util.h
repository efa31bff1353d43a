/* Minimal check macros for the proto-c host unit tests (run under
 * ASan+UBSan). A failed CHECK prints file, line and the expression, counts,
 * and the test goes on; main() returns test_proto_report(). */
#ifndef TEST_PROTO_UTIL_H
#define TEST_PROTO_UTIL_H

#include <inttypes.h>
#include <stdio.h>
#include <string.h>

static unsigned test_checks;
static unsigned test_failures;

#define CHECK(cond)                                                              \
    do {                                                                         \
        test_checks++;                                                           \
        if (!(cond)) {                                                           \
            test_failures++;                                                     \
            fprintf(stderr, "%s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #cond); \
        }                                                                        \
    } while (0)

#define CHECK_EQ_U(a, b)                                                          \
    do {                                                                          \
        unsigned long long a_ = (unsigned long long)(a), b_ = (unsigned long long)(b); \
        test_checks++;                                                            \
        if (a_ != b_) {                                                           \
            test_failures++;                                                      \
            fprintf(stderr, "%s:%d: %s == %llu, expected %s == %llu\n", __FILE__,  \
                    __LINE__, #a, a_, #b, b_);                                    \
        }                                                                         \
    } while (0)

#define CHECK_EQ_STR(a, b)                                                       \
    do {                                                                         \
        const char *a_ = (a), *b_ = (b);                                         \
        test_checks++;                                                           \
        if (strcmp(a_, b_) != 0) {                                               \
            test_failures++;                                                     \
            fprintf(stderr, "%s:%d: %s\n   got: \"%s\"\n  want: \"%s\"\n", __FILE__, \
                    __LINE__, #a, a_, b_);                                       \
        }                                                                        \
    } while (0)

#define CHECK_MEM(a, b, n)                                                       \
    do {                                                                         \
        test_checks++;                                                           \
        if (memcmp((a), (b), (n)) != 0) {                                        \
            test_failures++;                                                     \
            fprintf(stderr, "%s:%d: bytes differ: %s vs %s (%zu bytes)\n",        \
                    __FILE__, __LINE__, #a, #b, (size_t)(n));                    \
        }                                                                        \
    } while (0)

static inline int test_proto_report(const char *name)
{
    if (test_failures) {
        fprintf(stderr, "%s: %u of %u checks FAILED\n", name, test_failures, test_checks);
        return 1;
    }
    printf("%s: %u checks passed\n", name, test_checks);
    return 0;
}

/* xorshift32: deterministic test data. */
static inline uint32_t test_rand(uint32_t *s)
{
    uint32_t x = *s;
    x ^= x << 13;
    x ^= x >> 17;
    x ^= x << 5;
    *s = x;
    return x;
}

#endif
