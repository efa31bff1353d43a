/* Check macros for the fw-core host unit tests (run under ASan+UBSan).
 * A failed CHECK prints file, line and the values, counts, and the test
 * goes on; main() returns core_report(). */
#ifndef TEST_CORE_UTIL_H
#define TEST_CORE_UTIL_H

#include <stdio.h>
#include <string.h>

static unsigned core_checks;
static unsigned core_failures;

#define CHECK(cond)                                                                  \
    do {                                                                             \
        core_checks++;                                                               \
        if (!(cond)) {                                                               \
            core_failures++;                                                         \
            fprintf(stderr, "%s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #cond); \
        }                                                                            \
    } while (0)

#define CHECK_EQ(a, b)                                                                     \
    do {                                                                                   \
        long long a_ = (long long)(a), b_ = (long long)(b);                                \
        core_checks++;                                                                     \
        if (a_ != b_) {                                                                    \
            core_failures++;                                                               \
            fprintf(stderr, "%s:%d: %s == %lld, expected %s == %lld\n", __FILE__, __LINE__, \
                    #a, a_, #b, b_);                                                       \
        }                                                                                  \
    } while (0)

#define RUN(fn)                          \
    do {                                 \
        unsigned before_ = core_failures; \
        fn();                            \
        fprintf(stderr, "  %-44s %s\n", #fn, core_failures == before_ ? "ok" : "FAILED"); \
    } while (0)

static inline int core_report(const char *name)
{
    if (core_failures) {
        fprintf(stderr, "%s: %u of %u checks FAILED\n", name, core_failures, core_checks);
        return 1;
    }
    fprintf(stderr, "%s: all %u checks passed\n", name, core_checks);
    return 0;
}

#endif /* TEST_CORE_UTIL_H */
