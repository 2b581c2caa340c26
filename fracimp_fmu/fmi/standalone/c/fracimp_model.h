/* Interface between the FMI plumbing (fmi2.c, written once) and a generated model (model.c).
 *
 * model_config.h (generated) defines the sizes and facts of one model:
 *   MODEL_NAME, MODEL_GUID              the FMU's model name and GUID (strings)
 *   N_INPUTS, N_OUTPUTS, N_PARAMS       Real inputs, outputs, runtime parameters (fixed variability)
 *   N_FSTATE, N_ISTATE, N_DERIVED       core state (doubles, 64-bit counters), derived coefficients
 *   MULTIRATE                           1: a tick core (FAST_PERIOD, RATE_RATIO); 0: a plant (MAX_STEP)
 *                                       (FAST_PERIOD and RATE_RATIO read d->params where the tick grid
 *                                       is settable: use them where d is the ModelData)
 *   TICK_TOL, MAX_TICKS_PER_STEP        the tick contract; CONTINUITY_TOL for a plant
 *   TEXT_SIZE                           room for a calculated parameter's text written at run time
 *                                       (at the build's parameters: fracimp_text_size for others)
 *   DYNAMIC_WHAT                        what the memory the parameters size is, for messages
 */
#ifndef FRACIMP_MODEL_H
#define FRACIMP_MODEL_H

#include "fracimp_fp.h" /* first: no fused multiply-adds */
#include <stddef.h>
#include <stdint.h>
#include "model_config.h"

#define FRACIMP_MESSAGE_SIZE 1024

/* The options of the build command that made this FMU (messages that say how to rebuild it). */
#ifndef REBUILD_OPTIONS
#define REBUILD_OPTIONS "--standalone"
#endif
#ifndef DYNAMIC_WHAT
#define DYNAMIC_WHAT "the model's memory"
#endif

/* One FMU variable, in value-reference order. */
enum { V_REAL, V_INTEGER, V_BOOLEAN, V_STRING };
enum { K_INPUT, K_OUTPUT, K_PARAM, K_CONST, K_CALCULATED };

typedef struct {
    const char *name;
    int type;       /* V_* */
    int kind;       /* K_* */
    int index;      /* into inputs, outputs or params */
    const char *unit;
    double lo, hi;  /* allowed range of a parameter (K_PARAM) */
    int lo_closed, hi_closed;
    double value;   /* K_CONST numbers: the value the FMU was built with */
    const char *text; /* K_CONST / K_CALCULATED strings */
    const char *const *choices; /* a K_PARAM string: its allowed values (NULL-terminated); params holds
                                 * the index of the one set */
} VarInfo;

/* Phases of an instance (ModelData.phase). */
enum { P_INSTANTIATED, P_INITIALIZATION, P_STEP, P_TERMINATED };

/* Everything an FMU state holds (fmi2GetFMUstate copies it whole). Arrays have one spare element so
 * that no size is zero. */
typedef struct {
    int phase;
    int kept;                   /* a kept error: fmi2DoStep refuses until fmi2Reset or a good state */
    double t0, t_next, h_prev;
    double inputs[N_INPUTS + 1];
    double outputs[N_OUTPUTS + 1];
    double params[N_PARAMS + 1];
    double held[N_INPUTS + 1];  /* inputs held since the last input tick (tick cores) */
    double fs[N_FSTATE + 1];
    int64_t is[N_ISTATE + 1];   /* is[0]: the next tick to run (tick cores) */
    int sampled;                /* clocked ticks (FMI 3.0 event mode): an input tick since the last output tick */
    double derived[N_DERIVED + 1];
    int prepared;               /* fracimp_prepare succeeded: derived holds the coefficients in use */
    char error[FRACIMP_MESSAGE_SIZE];
    double *dyn;                /* memory the parameters size (fracimp_dynamic_size doubles), allocated at
                                 * initialisation, NULL where none; an FMU state holds its own copy */
    size_t n_dyn;
} ModelData;

/* The model data of an instance of the FMI 2.0 plumbing (NULL if c is none); fmi3.c builds on it. */
ModelData *fracimp_instance_data(void *c);

extern const VarInfo fracimp_variables[];
extern const size_t fracimp_n_variables;

/* Doubles of memory that d's parameters size (d->dyn, allocated before fracimp_prepare; 0: none). */
size_t fracimp_dynamic_size(const ModelData *d);
/* Bytes of the text buffer fracimp_text needs at d's parameters (at least TEXT_SIZE). */
size_t fracimp_text_size(const ModelData *d);
/* Initial core state from the parameters (and the outputs it shows); d->dyn, if any, zeroed. */
void fracimp_reset_state(ModelData *d);
/* Check the parameters together and compute the derived coefficients; 0, or 1 with msg filled. */
int fracimp_prepare(ModelData *d, char *msg, size_t size);
/* The text of the calculated parameter v as d has it: v->text, or written to buf (size bytes, at least
 * TEXT_SIZE) where coefficients computed at run time change it. */
const char *fracimp_text(const ModelData *d, const VarInfo *v, char *buf, size_t size);
#if MULTIRATE
void fracimp_tick(ModelData *d, int sample, const double *u, double *y);
#else
void fracimp_step(ModelData *d, double h, const double *u, double *y);
#endif

#endif
