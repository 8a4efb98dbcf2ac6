/* closed_loop.c - the paper scenario in plain C, for memory checkers (valgrind memcheck, ASan/LSan).
 *
 * Runs the compiled controller library against the plant FMU's binary, both loaded with
 * dlopen as a master would, with no Python in the process: every Ts the encoder readings
 * go to sensorless_step and its torque to fmi3DoStep. On the way it exercises the FMU's
 * error paths (a call in the wrong state, a bad input, a corrupted serialized state) and
 * the FMU state functions, then frees everything, so a checker sees every allocation.
 *
 * usage: closed_loop CONTROLLER.so PLANT.so PARAMS STOP_TIME
 *   PARAMS: written by tests/test_hardening.py: the controller's sensorless_params as
 *   raw bytes, then lines "value_reference value" of the plant parameters.
 * Prints "t_detect=<s> link=<i> t_switch=<s> mode=<m> degenerate=<n> fmu_errors=<n>".
 * Exit 0 on success, 1 on any unexpected status.
 */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "plant_variables.h"
#include "sensorless_controller.h"

typedef sensorless_status init_fn(sensorless_state *, const sensorless_params *, char *, int);
typedef sensorless_status step_fn(sensorless_state *, casadi_real, const casadi_real *, sensorless_output *);

static int fmu_errors;

static void log_message(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message) {
    (void)env, (void)category;
    if (status == fmi3Error) fmu_errors++;
    if (getenv("CLOSED_LOOP_VERBOSE")) fprintf(stderr, "fmu: %s\n", message);
}

/* Value reference of a variable by name, from the generated X-macro lists (never retyped). */
static fmi3ValueReference vr_of(const char *name) {
#define FIND(vr, vname, member, causality, rule, start) \
    if (strcmp(name, vname) == 0) return vr;
    PLANT_FLOAT64(FIND)
#undef FIND
    fprintf(stderr, "closed_loop: no variable %s\n", name);
    exit(1);
}

static void *sym(void *lib, const char *name) {
    void *f = dlsym(lib, name);
    if (!f) {
        fprintf(stderr, "closed_loop: %s: %s\n", name, dlerror());
        exit(1);
    }
    return f;
}

#define CHECK(cond, what)                                                  \
    do {                                                                   \
        if (!(cond)) {                                                     \
            fprintf(stderr, "closed_loop: %s failed (line %d)\n", what, __LINE__); \
            status = 1;                                                    \
            goto done;                                                     \
        }                                                                  \
    } while (0)

int main(int argc, char **argv) {
    void *ctl_lib = NULL, *plant_lib = NULL;
    FILE *params_file = NULL;
    fmi3Instance plant = NULL;
    fmi3FMUState saved = NULL, restored = NULL;
    fmi3Byte *blob = NULL;
    sensorless_params params;
    sensorless_state *ctl = NULL;
    sensorless_output out;
    char msg[256];
    double stop, t = 0, t_detect = -1, t_switch = -1;
    long k, steps, degenerate = 0;
    int status = 0, link = 0, mode = 0;
    if (argc != 5) {
        fprintf(stderr, "usage: closed_loop CONTROLLER.so PLANT.so PARAMS STOP_TIME\n");
        return 2;
    }
    stop = atof(argv[4]);
    ctl_lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    plant_lib = dlopen(argv[2], RTLD_NOW | RTLD_LOCAL);
    if (!ctl_lib || !plant_lib) {
        fprintf(stderr, "closed_loop: %s\n", dlerror());
        return 1;
    }
    {
        init_fn *init = (init_fn *)sym(ctl_lib, "sensorless_init");
        step_fn *step = (step_fn *)sym(ctl_lib, "sensorless_step");
        fmi3InstantiateCoSimulationTYPE *instantiate = (fmi3InstantiateCoSimulationTYPE *)sym(plant_lib, "fmi3InstantiateCoSimulation");
        fmi3EnterInitializationModeTYPE *enter = (fmi3EnterInitializationModeTYPE *)sym(plant_lib, "fmi3EnterInitializationMode");
        fmi3ExitInitializationModeTYPE *exit_init = (fmi3ExitInitializationModeTYPE *)sym(plant_lib, "fmi3ExitInitializationMode");
        fmi3GetFloat64TYPE *get = (fmi3GetFloat64TYPE *)sym(plant_lib, "fmi3GetFloat64");
        fmi3SetFloat64TYPE *set = (fmi3SetFloat64TYPE *)sym(plant_lib, "fmi3SetFloat64");
        fmi3DoStepTYPE *do_step = (fmi3DoStepTYPE *)sym(plant_lib, "fmi3DoStep");
        fmi3GetFMUStateTYPE *get_state = (fmi3GetFMUStateTYPE *)sym(plant_lib, "fmi3GetFMUState");
        fmi3SetFMUStateTYPE *set_state = (fmi3SetFMUStateTYPE *)sym(plant_lib, "fmi3SetFMUState");
        fmi3FreeFMUStateTYPE *free_state = (fmi3FreeFMUStateTYPE *)sym(plant_lib, "fmi3FreeFMUState");
        fmi3SerializedFMUStateSizeTYPE *state_size = (fmi3SerializedFMUStateSizeTYPE *)sym(plant_lib, "fmi3SerializedFMUStateSize");
        fmi3SerializeFMUStateTYPE *serialize = (fmi3SerializeFMUStateTYPE *)sym(plant_lib, "fmi3SerializeFMUState");
        fmi3DeserializeFMUStateTYPE *deserialize = (fmi3DeserializeFMUStateTYPE *)sym(plant_lib, "fmi3DeserializeFMUState");
        fmi3TerminateTYPE *terminate = (fmi3TerminateTYPE *)sym(plant_lib, "fmi3Terminate");
        fmi3FreeInstanceTYPE *free_instance = (fmi3FreeInstanceTYPE *)sym(plant_lib, "fmi3FreeInstance");
        const fmi3ValueReference q_vr[2] = {vr_of("q_meas[1]"), vr_of("q_meas[2]")};
        const fmi3ValueReference tau_vr[2] = {vr_of("tau[1]"), vr_of("tau[2]")};
        fmi3Boolean event, terminate_flag, early;
        fmi3Float64 last, q[2], nan_tau[2] = {0.0, 0.0};
        size_t size = 0;
        unsigned vr;
        double value;

        params_file = fopen(argv[3], "rb");
        CHECK(params_file && fread(&params, sizeof params, 1, params_file) == 1, "reading the controller parameters");
        ctl = malloc(sizeof *ctl); /* on the heap, so the checker watches its bounds */
        CHECK(ctl && init(ctl, &params, msg, (int)sizeof msg) == SENSORLESS_OK, "sensorless_init");

        plant = instantiate("closed_loop", PLANT_INSTANTIATION_TOKEN, NULL, fmi3False, fmi3False, fmi3False, fmi3False,
                            NULL, 0, NULL, log_message, NULL);
        CHECK(plant, "fmi3InstantiateCoSimulation");
        CHECK(do_step(plant, 0.0, 1e-3, fmi3True, &event, &terminate_flag, &early, &last) == fmi3Error,
              "doStep before initialization is an error");
        CHECK(get_state(plant, &saved) == fmi3Error && !saved, "fmi3GetFMUState before initialization is an error");
        while (fscanf(params_file, "%u %lf", &vr, &value) == 2)
            CHECK(set(plant, &vr, 1, &value, 1) == fmi3OK, "setting a plant parameter");
        CHECK(enter(plant, fmi3False, 0, 0.0, fmi3False, 0) == fmi3OK, "fmi3EnterInitializationMode");
        CHECK(exit_init(plant) == fmi3OK, "fmi3ExitInitializationMode");
        nan_tau[0] = strtod("nan", NULL);
        CHECK(set(plant, tau_vr, 2, nan_tau, 2) == fmi3Error, "a NaN input is an error");

        steps = (long)(stop / params.Ts + 0.5);
        for (k = 0; k <= steps; k++) {
            sensorless_status st;
            t = (double)k * params.Ts;
            CHECK(get(plant, q_vr, 2, q, 2) == fmi3OK, "fmi3GetFloat64");
            st = step(ctl, t, q, &out);
            CHECK(st == SENSORLESS_OK || st == SENSORLESS_ERR_DEGENERATE, "sensorless_step");
            degenerate += st == SENSORLESS_ERR_DEGENERATE;
            if (out.mode != SENSORLESS_FREE && t_detect < 0) t_detect = t;
            if (out.mode == SENSORLESS_HYBRID && t_switch < 0) t_switch = t;
            mode = out.mode;
            link = out.detected_link; /* the most distal link seen so far */
            if (k == steps) break;
            CHECK(set(plant, tau_vr, 2, out.tau, 2) == fmi3OK, "fmi3SetFloat64");
            CHECK(do_step(plant, t, params.Ts, fmi3True, &event, &terminate_flag, &early, &last) == fmi3OK,
                  "fmi3DoStep");
            if (k == steps / 2) { /* round trip of the FMU state: serialize, corrupt, restore */
                CHECK(get_state(plant, &saved) == fmi3OK, "fmi3GetFMUState");
                CHECK(state_size(plant, saved, &size) == fmi3OK && size > 8, "fmi3SerializedFMUStateSize");
                CHECK((blob = malloc(size)) != NULL, "malloc");
                CHECK(serialize(plant, saved, blob, size) == fmi3OK, "fmi3SerializeFMUState");
                CHECK(deserialize(plant, blob, size - 1, &restored) == fmi3Error && !restored,
                      "a truncated state is an error");
                blob[0] ^= 0xff;
                CHECK(deserialize(plant, blob, size, &restored) == fmi3Error, "a corrupted state is an error");
                blob[0] ^= 0xff;
                CHECK(deserialize(plant, blob, size, &restored) == fmi3OK, "fmi3DeserializeFMUState");
                CHECK(deserialize(plant, blob, size, &restored) == fmi3OK, "fmi3DeserializeFMUState (reusing)");
                CHECK(set_state(plant, restored) == fmi3OK, "fmi3SetFMUState");
            }
        }
        CHECK(terminate(plant) == fmi3OK, "fmi3Terminate");
        CHECK(terminate(plant) == fmi3Error, "a second fmi3Terminate is an error");
    done:
        if (plant) {
            if (saved) free_state(plant, &saved);
            if (restored) free_state(plant, &restored);
            free_instance(plant);
        }
    }
    printf("t_detect=%.4f link=%d t_switch=%.4f mode=%d degenerate=%ld fmu_errors=%d\n", t_detect, link, t_switch, mode,
           degenerate, fmu_errors);
    free(blob);
    free(ctl);
    if (params_file) fclose(params_file);
    dlclose(plant_lib);
    dlclose(ctl_lib);
    return status;
}
