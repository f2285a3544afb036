/* What a real-time target forbids after initialization, counted (tests/test_native_fmu.py): loaded before
 * the FMU with LD_PRELOAD, it counts the calls of the allocator, of file opening and of mutex locking made
 * between rt_probe_start() and rt_probe_stop(), then forwards each call to libc. */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <pthread.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <fcntl.h>

static volatile int counting;
static volatile long allocations, opens, locks;

void rt_probe_start(void) { allocations = opens = locks = 0; counting = 1; }
void rt_probe_stop(long *a, long *o, long *l) { counting = 0; *a = allocations; *o = opens; *l = locks; }

#define NEXT(name) static __typeof__(name) *next_##name; if (!next_##name) next_##name = dlsym(RTLD_NEXT, #name)

void *malloc(size_t size) {
    extern void *__libc_malloc(size_t);
    if (counting) allocations++;
    return __libc_malloc(size);
}
void *calloc(size_t n, size_t size) {
    extern void *__libc_calloc(size_t, size_t);
    if (counting) allocations++;
    return __libc_calloc(n, size);
}
void *realloc(void *p, size_t size) {
    extern void *__libc_realloc(void *, size_t);
    if (counting) allocations++;
    return __libc_realloc(p, size);
}
void free(void *p) {
    extern void __libc_free(void *);
    if (counting && p) allocations++;
    __libc_free(p);
}
FILE *fopen(const char *path, const char *mode) {
    NEXT(fopen);
    if (counting) opens++;
    return next_fopen(path, mode);
}
int open(const char *path, int flags, ...) {
    NEXT(open);
    va_list args;
    va_start(args, flags);
    int mode = va_arg(args, int);
    va_end(args);
    if (counting) opens++;
    return next_open(path, flags, mode);
}
int pthread_mutex_lock(pthread_mutex_t *m) {
    NEXT(pthread_mutex_lock);
    if (counting) locks++;
    return next_pthread_mutex_lock(m);
}
