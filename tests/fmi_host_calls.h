/* The FMI calls the C test hosts (native_fuzz_host.c, native_lifecycle_host.c) make alike in
   FMI 2 and FMI 3, under one name each: the instance type, one co-simulation step, the FMU
   state calls and the lifecycle's end. Include after the FMI headers, with FUZZ_FMI set. */
#ifndef FMI_HOST_CALLS_H
#define FMI_HOST_CALLS_H

#if FUZZ_FMI == 3
typedef fmi3Instance instance_t;
static int do_step(instance_t c, double t, double h) {
    fmi3Boolean a, b, e;
    fmi3Float64 last;
    return fmi3DoStep(c, t, h, 1, &a, &b, &e, &last);
}
#define GET_STATE fmi3GetFMUState
#define SET_STATE fmi3SetFMUState
#define FREE_STATE fmi3FreeFMUState
#define STATE_SIZE fmi3SerializedFMUStateSize
#define SERIALIZE(c, s, bytes, size) fmi3SerializeFMUState(c, s, bytes, size)
#define DESERIALIZE(c, bytes, size, s) fmi3DeserializeFMUState(c, bytes, size, s)
#define RESET fmi3Reset
#define TERMINATE fmi3Terminate
#define FREE_INSTANCE fmi3FreeInstance
#else
typedef fmi2Component instance_t;
static int do_step(instance_t c, double t, double h) { return fmi2DoStep(c, t, h, 1); }
#define GET_STATE fmi2GetFMUstate
#define SET_STATE fmi2SetFMUstate
#define FREE_STATE fmi2FreeFMUstate
#define STATE_SIZE fmi2SerializedFMUstateSize
#define SERIALIZE(c, s, bytes, size) fmi2SerializeFMUstate(c, s, (fmi2Byte*)(bytes), size)
#define DESERIALIZE(c, bytes, size, s) fmi2DeSerializeFMUstate(c, (const fmi2Byte*)(bytes), size, s)
#define RESET fmi2Reset
#define TERMINATE fmi2Terminate
#define FREE_INSTANCE fmi2FreeInstance
#endif

#endif /* FMI_HOST_CALLS_H */
