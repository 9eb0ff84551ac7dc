/* The FMI logger and status names shared by the C hosts (host.c, loop_host.c). */
#ifndef EXO_HOST_LOG_H
#define EXO_HOST_LOG_H
#include <stdarg.h>
#include <stdio.h>
#include "fmi2Functions.h"

static const char *STATUS[] = {"fmi2OK", "fmi2Warning", "fmi2Discard", "fmi2Error",
                               "fmi2Fatal", "fmi2Pending"};

/* Every message to stderr as "[instance] status category: message". */
static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    (void)env;
    va_list ap;
    fprintf(stderr, "[%s] %s %s: ", instance ? instance : "?",
            (unsigned)status <= 5 ? STATUS[status] : "?", category ? category : "");
    va_start(ap, message);
    vfprintf(stderr, message, ap);
    va_end(ap);
    fputc('\n', stderr);
}
#endif
