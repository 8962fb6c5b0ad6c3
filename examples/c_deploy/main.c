/* Runs the exported README loop (readme_loop.py) for 10,000 ticks and prints its trajectory:
 * one line per tick, "t ref y" (s, m, m), every value with 17 significant digits (exact doubles).
 * Build: python readme_loop.py build && cc -O2 -Ibuild main.c build/loop.o -lm -o loop */
#include <stdio.h>
#include <stdlib.h>

#include "loop.h"

#define TICKS 10000

int main(void)
{
    loop_state *s = loop_new();
    double out[LOOP_N_OUTPUTS];   /* out[0] ref, out[1] y: see loop.h */
    if (s == NULL) {
        fprintf(stderr, "loop_new: out of memory\n");
        return 1;
    }
    for (long k = 0; k < TICKS; k++) {
        int rc = loop_step(s, NULL, out);   /* no inputs: LOOP_N_INPUTS is 0 */
        if (rc < 0) {
            fprintf(stderr, "loop_step: %s\n", loop_last_error(s));
            loop_free(s);
            return 1;
        }
        printf("%.17g %.17g %.17g\n", k * LOOP_DT, out[0], out[1]);
    }
    loop_free(s);
    return 0;
}
