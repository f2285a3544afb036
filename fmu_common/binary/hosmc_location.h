/*
 * The resource location an FMI host hands at instantiation: FMI 2.0's fmuResourceLocation (a file URI,
 * RFC 8089) or FMI 3.0's resourcePath (an absolute path). Only the back ends that read resources (the Python
 * host: the slave's modules live there) ask for it; a native FMU reads none.
 */
#ifndef HOSMC_LOCATION_H
#define HOSMC_LOCATION_H

#include <stddef.h>

/* The local folder of `location`: a file URI (file:/p, file:///p, file://localhost/p; percent-decoded) or an
 * absolute path taken as it is; 1, or 0 with a reason naming `argument` (the standard's name of it). */
int hosmc_resource_folder(const char *location, const char *argument, char *out, size_t size, char *why,
                          size_t why_size);

#endif
