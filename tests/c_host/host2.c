/*
 * Minimal FMI 2.0 host (a non-Python process) for the native tcp-muscle FMU: the program of
 * native_host.h for FMI 2.0 (usage and output there).
 * Build: cc -I<fmi2 headers> host2.c -ldl -lm
 *
 * usage: host2 FMU_DIR MODEL_ID GUID me|cs T_END DT P_VR P F_VR F VR...
 */
#include "native_host.h"

int main(int argc, char **argv) { return native_host_main(argc, argv, 2, "linux64"); }
