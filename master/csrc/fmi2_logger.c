/* The master's fmi2CallbackLogger: formats the FMU's printf-style message (FMI 2.0 section 2.1.5;
 * the logger is a C variadic function, which stable Rust cannot define) and hands the text to
 * `cosim_fmi2_log` in master/src/fmi2_sys.rs. Built by master/build.rs with the system C compiler. */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>

extern void cosim_fmi2_log(void *env, const char *instance, int status, const char *category,
                           const char *message);

void cosim_fmi2_logger(void *env, const char *instance, int status, const char *category,
                       const char *message, ...) {
    if (message == NULL) {
        cosim_fmi2_log(env, instance, status, category, NULL);
        return;
    }
    va_list ap;
    va_start(ap, message);
    int n = vsnprintf(NULL, 0, message, ap);
    va_end(ap);
    char *buf = n >= 0 ? malloc((size_t)n + 1) : NULL;
    if (buf == NULL) {
        /* unformattable or out of memory: pass the format itself */
        cosim_fmi2_log(env, instance, status, category, message);
        return;
    }
    va_start(ap, message);
    vsnprintf(buf, (size_t)n + 1, message, ap);
    va_end(ap);
    cosim_fmi2_log(env, instance, status, category, buf);
    free(buf);
}
