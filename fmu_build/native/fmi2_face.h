/* RodFMU's native FMI 2.0 face: the FMI 2.0 types (written from the standard's text) and
 * the list of the co-simulation functions that the loader (fmi2_loader.c, the FMU's
 * binaries/<platform>/RodFMU.so) forwards to the Python face (fmi2_python.c).
 *
 * The loader links nothing but libc; it finds a Python, makes libpython's symbols global
 * and then loads the Python face, whose references to libpython resolve against them. */
#ifndef RODFMU_FMI2_FACE_H
#define RODFMU_FMI2_FACE_H

#include <stddef.h>

typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef void *fmi2FMUstate;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef char fmi2Char;
typedef const fmi2Char *fmi2String;
typedef char fmi2Byte;

#define fmi2True 1
#define fmi2False 0

typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;
typedef enum {
    fmi2DoStepStatus, fmi2PendingStatus, fmi2LastSuccessfulTime, fmi2Terminated
} fmi2StatusKind;

typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment, fmi2String instanceName,
                                   fmi2Status, fmi2String category, fmi2String message, ...);
typedef void *(*fmi2CallbackAllocateMemory)(size_t, size_t);
typedef void (*fmi2CallbackFreeMemory)(void *);
typedef void (*fmi2StepFinished)(fmi2ComponentEnvironment, fmi2Status);

typedef struct {
    fmi2CallbackLogger logger;
    fmi2CallbackAllocateMemory allocateMemory;
    fmi2CallbackFreeMemory freeMemory;
    fmi2StepFinished stepFinished;
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

#define RODFMU_EXPORT __attribute__((visibility("default")))

/* Functions with an fmi2Status result, forwarded as they are:
 * X(name, parameter list, argument list) */
#define RODFMU_FMI2_FORWARDED(X)                                                              \
    X(fmi2SetDebugLogging, (fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cats[]), \
      (c, on, n, cats))                                                                       \
    X(fmi2SetupExperiment, (fmi2Component c, fmi2Boolean tolDefined, fmi2Real tol,           \
                            fmi2Real start, fmi2Boolean stopDefined, fmi2Real stop),         \
      (c, tolDefined, tol, start, stopDefined, stop))                                         \
    X(fmi2EnterInitializationMode, (fmi2Component c), (c))                                    \
    X(fmi2ExitInitializationMode, (fmi2Component c), (c))                                     \
    X(fmi2Terminate, (fmi2Component c), (c))                                                  \
    X(fmi2Reset, (fmi2Component c), (c))                                                      \
    X(fmi2GetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]),  \
      (c, vr, n, v))                                                                          \
    X(fmi2GetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n,             \
                       fmi2Integer v[]), (c, vr, n, v))                                       \
    X(fmi2GetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n,             \
                       fmi2Boolean v[]), (c, vr, n, v))                                       \
    X(fmi2GetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n,              \
                      fmi2String v[]), (c, vr, n, v))                                         \
    X(fmi2SetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n,                \
                    const fmi2Real v[]), (c, vr, n, v))                                       \
    X(fmi2SetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n,             \
                       const fmi2Integer v[]), (c, vr, n, v))                                 \
    X(fmi2SetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n,             \
                       const fmi2Boolean v[]), (c, vr, n, v))                                 \
    X(fmi2SetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n,              \
                      const fmi2String v[]), (c, vr, n, v))                                   \
    X(fmi2GetFMUstate, (fmi2Component c, fmi2FMUstate *s), (c, s))                            \
    X(fmi2SetFMUstate, (fmi2Component c, fmi2FMUstate s), (c, s))                             \
    X(fmi2FreeFMUstate, (fmi2Component c, fmi2FMUstate *s), (c, s))                           \
    X(fmi2SerializedFMUstateSize, (fmi2Component c, fmi2FMUstate s, size_t *size),           \
      (c, s, size))                                                                           \
    X(fmi2SerializeFMUstate, (fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t size),   \
      (c, s, b, size))                                                                        \
    X(fmi2DeSerializeFMUstate, (fmi2Component c, const fmi2Byte b[], size_t size,            \
                                fmi2FMUstate *s), (c, b, size, s))                            \
    X(fmi2GetDirectionalDerivative, (fmi2Component c, const fmi2ValueReference u[], size_t nu, \
                                     const fmi2ValueReference z[], size_t nz,                 \
                                     const fmi2Real dz[], fmi2Real du[]),                     \
      (c, u, nu, z, nz, dz, du))                                                              \
    X(fmi2SetRealInputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], size_t n, \
                                    const fmi2Integer order[], const fmi2Real v[]),           \
      (c, vr, n, order, v))                                                                   \
    X(fmi2GetRealOutputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], size_t n, \
                                     const fmi2Integer order[], fmi2Real v[]),                \
      (c, vr, n, order, v))                                                                   \
    X(fmi2DoStep, (fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noPrior),             \
      (c, t, h, noPrior))                                                                     \
    X(fmi2CancelStep, (fmi2Component c), (c))                                                 \
    X(fmi2GetStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Status *v), (c, k, v))     \
    X(fmi2GetRealStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Real *v), (c, k, v))   \
    X(fmi2GetIntegerStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Integer *v),        \
      (c, k, v))                                                                              \
    X(fmi2GetBooleanStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v),        \
      (c, k, v))                                                                              \
    X(fmi2GetStringStatus, (fmi2Component c, const fmi2StatusKind k, fmi2String *v), (c, k, v))

/* What the loader tells the Python face when it starts it. */
typedef struct {
    int python_was_running;     /* the host process had an initialized Python already */
} rodfmu_face_start_info;

/* Python face entry points besides the forwarded functions (prefix "face_"):
 *   int face_start(const rodfmu_face_start_info *, char *message, size_t size);
 *       0 = ready; otherwise message says why (status fmi2Error; 2 = fmi2Fatal)
 *   fmi2Component face_fmi2Instantiate(...same as fmi2Instantiate...);
 *   void face_fmi2FreeInstance(fmi2Component); */
#endif
