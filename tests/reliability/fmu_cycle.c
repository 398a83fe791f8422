/* The instance cycle of issue 14 through the FMI 2.0 C ABI, for valgrind and heaptrack:
 * instantiate, (setString), setupExperiment, enter/exit initialization, terminate, freeInstance,
 * with the library loaded and unloaded around every instance when DLCLOSE is set (what fmpy does).
 * Prints the resident memory (KiB) at a few cycles. The suite's own check of the same loop is
 * tests/tests/fmu_instances.rs; this driver is for the memory checkers (docs/verification.md):
 *
 *   gcc -O1 -o fmu_cycle tests/reliability/fmu_cycle.c -ldl
 *   unzip -o target/fmu/circulation.fmu -d /tmp/circ
 *   DLCLOSE=1 valgrind --leak-check=full ./fmu_cycle /tmp/circ/binaries/linux64/circulation.so GUID 50
 *   DLCLOSE=1 valgrind --leak-check=full ./fmu_cycle /tmp/heart/binaries/linux64/heart3d.so GUID 50 \
 *       "$PWD/models/scenes/lumped.toml" VR_OF_scene
 */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <unistd.h>

typedef void *C;
typedef struct {
  void (*logger)(void *, const char *, int, const char *, const char *, ...);
  void *(*alloc)(size_t, size_t);
  void (*freem)(void *);
  void *step_finished;
  void *env;
} Callbacks;

static void quiet(void *e, const char *n, int s, const char *c, const char *m, ...) {
  (void)e; (void)n; (void)s; (void)c; (void)m;
}

static long rss_kib(void) {
  long a = 0, r = 0;
  FILE *f = fopen("/proc/self/statm", "r");
  if (f) { if (fscanf(f, "%ld %ld", &a, &r) != 2) r = 0; fclose(f); }
  return r * sysconf(_SC_PAGESIZE) / 1024;
}

int main(int argc, char **argv) {
  if (argc < 4) { fprintf(stderr, "usage: %s LIB.so GUID CYCLES [STRING_VALUE VR]\n", argv[0]); return 2; }
  const char *lib = argv[1], *guid = argv[2];
  int n = atoi(argv[3]);
  const char *str = argc > 5 ? argv[4] : NULL;
  unsigned vr = argc > 5 ? (unsigned)atoi(argv[5]) : 0;
  Callbacks cb = {quiet, calloc, free, NULL, NULL};
  void *h = NULL;
  for (int i = 0; i <= n; i++) {
    if (!h) {
      h = dlopen(lib, RTLD_NOW);
      if (!h) { fprintf(stderr, "%s\n", dlerror()); return 1; }
    }
    C (*inst)(const char *, int, const char *, const char *, const Callbacks *, int, int) = dlsym(h, "fmi2Instantiate");
    int (*setup)(C, int, double, double, int, double) = dlsym(h, "fmi2SetupExperiment");
    int (*enter)(C) = dlsym(h, "fmi2EnterInitializationMode");
    int (*exitm)(C) = dlsym(h, "fmi2ExitInitializationMode");
    int (*term)(C) = dlsym(h, "fmi2Terminate");
    void (*fr)(C) = dlsym(h, "fmi2FreeInstance");
    int (*sets)(C, const unsigned *, size_t, const char *const *) = dlsym(h, "fmi2SetString");
    C c = inst("cycle", 1, guid, "file:///tmp", &cb, 0, 0);
    if (!c) { fprintf(stderr, "fmi2Instantiate failed\n"); return 1; }
    if (str && sets(c, &vr, 1, &str)) { fprintf(stderr, "fmi2SetString failed\n"); return 1; }
    if (setup(c, 0, 0, 0.0, 1, 1.2) || enter(c) || exitm(c) || term(c)) { fprintf(stderr, "FMI call failed\n"); return 1; }
    fr(c);
    if (getenv("DLCLOSE")) { dlclose(h); h = NULL; }
    if (i == 0 || i == 10 || (n >= 4 && i % (n / 4) == 0)) printf("cycle %d rss %ld KiB\n", i, rss_kib());
  }
  if (h) dlclose(h);
  return 0;
}
