/* Replays recorded inputs through an exported controller (ctrl.h, ctrl.o) and writes what it answers.
 *
 *   replay < inputs.bin > outputs.bin
 *
 * stdin: per tick CTRL_N_INPUTS doubles (in the order of ctrl.h), until end of file. stdout: per tick
 * CTRL_N_OUTPUTS doubles and then ctrl_step's return code as a double (0, or 1 once a block asked to
 * stop; the steps go on, as sim.step's do). A kernel error (< 0) ends the program with its message.
 * Build: cc -O2 -Ibuild/palpation replay.c build/palpation/ctrl.o -lm -o replay */
#include <stdio.h>
#include <stdlib.h>

#include "ctrl.h"

#if CTRL_N_INPUTS < 1
#error "replay.c reads the inputs of every tick: the controller needs at least one"
#endif

int main(void)
{
    double in[CTRL_N_INPUTS], out[CTRL_N_OUTPUTS + 1];
    ctrl_state *s = ctrl_new();
    if (s == NULL) {
        fprintf(stderr, "ctrl_new: out of memory\n");
        return 1;
    }
    while (fread(in, sizeof(double), CTRL_N_INPUTS, stdin) == CTRL_N_INPUTS) {
        int rc = ctrl_step(s, in, out);
        if (rc < 0) {
            fprintf(stderr, "ctrl_step: %s\n", ctrl_last_error(s));
            ctrl_free(s);
            return 1;
        }
        out[CTRL_N_OUTPUTS] = rc;
        fwrite(out, sizeof(double), CTRL_N_OUTPUTS + 1, stdout);
    }
    ctrl_free(s);
    return 0;
}
