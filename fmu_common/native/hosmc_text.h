/*
 * What every native FMU's front and model share for words: Python's repr of a float (messages name values as
 * the Python FMUs do) and the parameter problems of fmu_common/parameters.py `check_values`, collected and
 * "; "-joined as ParameterError words them. The table they read is the FMU's generated hosmc_params.h.
 */
#ifndef HOSMC_TEXT_H
#define HOSMC_TEXT_H

#include <stddef.h>

/* No fused multiply-add in any native FMU: the Python reference rounds every product, and an importer's
 * compiler flags are not ours (GCC fuses by default outside ISO C modes wherever the target has an FMA:
 * aarch64 always, x86-64 with -mfma). Clang takes the standard pragma; GCC ignores it and takes its optimize
 * pragma instead, which also stops inlining across the files (0.3 us a step here), so only where it can fuse. */
#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF
#elif defined(__GNUC__) && (defined(__aarch64__) || defined(__FMA__) || defined(__ARM_FEATURE_FMA))
#pragma GCC optimize("fp-contract=off")
#endif

#define HOSMC_WHY_SIZE 512

/* The first problem of a refused set, by parts (ParameterError's variable, value and reason). */
typedef struct {
    int index;
    char value[48], reason[HOSMC_WHY_SIZE];
} HosmcProblem;

/* Problems being collected into one text. */
typedef struct {
    char *text;
    size_t size, used;
    int count;
    HosmcProblem *first;
} HosmcProblems;

/* Python's repr of a float */
void hosmc_repr(double v, char *out, size_t size);
/* a parameter's value as Python shows it (an integer parameter's is an int) */
void hosmc_shown(int index, double v, char *out, size_t size);
/* one problem of parameter `index` (its value read from p), the reason formatted */
void hosmc_problem(HosmcProblems *pr, int index, const double *p, const char *format, ...)
    __attribute__((format(printf, 4, 5)));
/* check_values for one parameter, and for all */
void hosmc_check_one(HosmcProblems *pr, const double *p, int index);
int hosmc_check_all(HosmcProblems *pr, const double *p);
/* A value's own problems, as fmi2Set* refuses them while stepping: their count, the text in why. */
int hosmc_check_value(int index, double value, char *why, size_t size);

#endif
