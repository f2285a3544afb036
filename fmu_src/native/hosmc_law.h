/*
 * The controller's laws in C: the native twin of fmu_src/laws/ (the readable reference, which this follows
 * operation for operation, so that the back-to-back tests in tests/test_native_law.py can hold it to 1e-12).
 *
 * The parameter table is generated (hosmc_params.h, by hosmc.builder.native_header): no default, range or
 * index is written here. Memory: hosmc_law_init allocates the RBF weights once; hosmc_law_step allocates
 * nothing, reads no file, takes no lock, and does the same work at every call.
 */
#ifndef HOSMC_LAW_H
#define HOSMC_LAW_H

#include <stddef.h>

#include "hosmc_params.h"
#include "hosmc_text.h"

typedef struct {
    double u, e, sigma, s[HOSMC_R_MAX], drive, f_hat, g_hat, varsigma_hat;
    int saturated;
} HosmcOutput;

typedef struct {
    /* parameters, read by setup */
    double p[HOSMC_NPARAMS];
    int law, r, n;
    double lambdas[HOSMC_N > 1 ? HOSMC_N - 1 : 1], lambda_i, alphas[HOSMC_R_MAX - 1], k[HOSMC_R_MAX], eps2;
    double u_max, g_min, g_max, zeta_c[HOSMC_R_MAX - 1], eso_gains[HOSMC_N + 1], g_prior;
    /* the RBF layer: fixed at init */
    int inputs;
    size_t m;
    double *affine;    /* m x (inputs + 1) */
    double inv_width2;
    double *scratch;   /* 6 m: psi, the new W_f and W_g, and 3 m of work for the projection */
    /* states */
    double integral, z[HOSMC_R_MAX - 1];
    double *weights;   /* 2 x m: W_f then W_g */
    double varsigma_hat, v_twist, v_sta;
    int composite_on, observer_on;
    double composite[2], observer[HOSMC_N + 1];
    char why[HOSMC_WHY_SIZE]; /* the last refusal, naming the variable */
} HosmcLaw;

/* 0, or -1 with law->why (the memory for the RBF layer could not be had). Every parameter as given. */
int hosmc_law_init(HosmcLaw *law, const double *params);
/* A retune of the tunable parameters (the states kept). */
void hosmc_law_setup(HosmcLaw *law, const double *params);
void hosmc_law_free(HosmcLaw *law);
/* u_k from x[0..n-1], yd[0..n] and the step h; every state advanced to t_k + h. 0, or -1 with law->why
 * (the states unchanged). */
int hosmc_law_step(HosmcLaw *law, const double *x, const double *yd, double h, HosmcOutput *out);
/* The Real outputs in the FMU's order: u, e, sigma, s_0..s_3, drive, f_hat, g_hat, varsigma_hat */
void hosmc_law_outputs(const HosmcOutput *o, double *out);

/* Every problem of a parameter set, as parameters.validate words them ("; "-joined into why): their count;
 * `first` (may be NULL) gets the first one's parts. */
int hosmc_check(const double *params, char *why, size_t size, HosmcProblem *first);

#endif
