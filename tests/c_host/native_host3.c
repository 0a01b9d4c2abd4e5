/*
 * Minimal FMI 3.0 host (a non-Python process) for the native tcp-muscle FMU: the program of
 * native_host.h for FMI 3.0 (usage and output there).
 * Build: cc -I<fmi3 headers> native_host3.c -ldl -lm
 *
 * usage: native_host3 FMU_DIR MODEL_ID TOKEN me|cs T_END DT P_VR P F_VR F VR...
 */
#include "native_host.h"

int main(int argc, char **argv) { return native_host_main(argc, argv, 3, "x86_64-linux"); }
