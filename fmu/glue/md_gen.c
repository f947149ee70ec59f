/* Writes a model's modelDescription.xml from its variable table in model.c,
 * so the table is the one source of truth for names, units, start values,
 * ranges and the model structure.
 *
 * Built with FMI_VERSION 2 (the default) it writes FMI 2.0 (Model Exchange and
 * Co-Simulation, or Co-Simulation only for sampled data):
 *     md_gen modelDescription.xml SOURCE_FILE...
 * Built with -DFMI_VERSION=3 it writes FMI 3.0 Co-Simulation, and the source
 * files go into the build description FMI 3.0 keeps beside them:
 *     md_gen modelDescription.xml sources/buildDescription.xml SOURCE_FILE...
 */
#include <stdio.h>
#include <string.h>

#include "model.h"

#ifndef FMI_VERSION
#define FMI_VERSION 2
#endif

static const char *CAUSALITY[] = {"parameter", "input", "output", "local"};
static const char *TYPE[] = {FMI_VERSION == 3 ? "Float64" : "Real",
                             FMI_VERSION == 3 ? "Int32" : "Integer", "Boolean"};

/* Sampled-data models (SAMPLE_TIME in config.h): Co-Simulation only, discrete
 * outputs and states, the sample time as the default step. */
#ifdef SAMPLE_TIME
#define SAMPLED 1
#define DEFAULT_STEP SAMPLE_TIME
#else
#define SAMPLED 0
#define DEFAULT_STEP 1e-4
#endif
#ifdef NO_DIRECT_FEEDTHROUGH
#define NO_FEEDTHROUGH 1
#else
#define NO_FEEDTHROUGH 0
#endif
/* A sample clock (FMI 3.0): Event Mode, and the clock after 'time'. */
#ifdef SAMPLE_CLOCK
#define CLOCKED 1
#else
#define CLOCKED 0
#endif

static int index_of_state(int vr) {
    for (int i = 0; i < MODEL_N_STATES; i++)
        if (MODEL_STATES[i] == vr) return i;
    return -1;
}

static int index_of_derivative(int vr) {
    for (int i = 0; i < MODEL_N_STATES; i++)
        if (MODEL_DERIVATIVES[i] == vr) return i;
    return -1;
}

static void write_units(FILE *f) {
    int any = 0;
    for (int vr = 0; vr < MODEL_N_VARS; vr++) any |= MODEL_VARS[vr].unit != NULL;
    if (!any) return; /* the schema wants at least one Unit in UnitDefinitions */
    fprintf(f, "  <UnitDefinitions>\n");
    for (int vr = 0; vr < MODEL_N_VARS; vr++) {
        const char *unit = MODEL_VARS[vr].unit;
        int seen = unit == NULL;
        for (int j = 0; j < vr && !seen; j++)
            seen = MODEL_VARS[j].unit && strcmp(MODEL_VARS[j].unit, unit) == 0;
        if (!seen) fprintf(f, "    <Unit name=\"%s\"/>\n", unit);
    }
    fprintf(f, "  </UnitDefinitions>\n");
}

static const char *variability(const VarInfo *var) {
    return var->causality == CAUSALITY_PARAMETER ? "fixed"
           : var->type == TYPE_REAL && !SAMPLED   ? "continuous"
           : var->type == TYPE_REAL && var->causality == CAUSALITY_INPUT
               ? "continuous" /* a master may feed any signal */
               : "discrete";
}

/* The attributes of both versions' type elements: unit, min, max, start. */
static void write_value_attributes(FILE *f, const VarInfo *var) {
    const int has_start =
        var->causality == CAUSALITY_PARAMETER || var->causality == CAUSALITY_INPUT;
    if (var->unit) fprintf(f, " unit=\"%s\"", var->unit);
    if (var->type == TYPE_REAL && var->min > -INFINITY) fprintf(f, " min=\"%.17g\"", var->min);
    if (var->type == TYPE_REAL && var->max < INFINITY) fprintf(f, " max=\"%.17g\"", var->max);
    if (var->type == TYPE_INTEGER && var->min > -INFINITY) fprintf(f, " min=\"%d\"", (int)var->min);
    if (var->type == TYPE_INTEGER && var->max < INFINITY) fprintf(f, " max=\"%d\"", (int)var->max);
    if (has_start && var->type == TYPE_REAL) fprintf(f, " start=\"%.17g\"", var->start);
    if (has_start && var->type == TYPE_INTEGER) fprintf(f, " start=\"%d\"", (int)var->start);
    if (has_start && var->type == TYPE_BOOLEAN)
        fprintf(f, " start=\"%s\"", var->start != 0.0 ? "true" : "false");
}

static void write_description(FILE *f, const VarInfo *var) {
    if (var->description) fprintf(f, " description=\"%s\"", var->description);
}

/* Outputs, states and derivatives are all computed at initialization. */
static int is_initial_unknown(int vr) {
    return MODEL_VARS[vr].causality == CAUSALITY_OUTPUT ||
           (FMI_VERSION == 2 && (index_of_state(vr) >= 0 || index_of_derivative(vr) >= 0));
}

/* Without a dependencies attribute an output depends on every input (FMI 2.0,
 * 2.2.8; FMI 3.0, 2.4.8); a model without direct feedthrough says it depends on none. */
static const char *dependencies(int vr) {
    return NO_FEEDTHROUGH && MODEL_VARS[vr].causality == CAUSALITY_OUTPUT ? " dependencies=\"\""
                                                                          : "";
}

#if FMI_VERSION == 2

static void write_interface(FILE *f, const char *element, const char *extra, int n_sources,
                            char **sources) {
    fprintf(f, "  <%s modelIdentifier=\"%s\" canGetAndSetFMUstate=\"true\" "
            "canNotUseMemoryManagementFunctions=\"true\"%s>\n    <SourceFiles>\n",
            element, MODEL_IDENTIFIER, extra);
    for (int i = 0; i < n_sources; i++) fprintf(f, "      <File name=\"%s\"/>\n", sources[i]);
    fprintf(f, "    </SourceFiles>\n  </%s>\n", element);
}

static void write_header(FILE *f, int argc, char **argv) {
    fprintf(f, "<fmiModelDescription fmiVersion=\"2.0\" modelName=\"%s\" guid=\"%s\"\n"
            "  description=\"%s\"\n  generationTool=\"linkage-cosim\" "
            "variableNamingConvention=\"flat\" numberOfEventIndicators=\"0\">\n",
            MODEL_IDENTIFIER, MODEL_GUID, MODEL_DESCRIPTION);
    if (!SAMPLED) write_interface(f, "ModelExchange", "", argc - 2, argv + 2);
    write_interface(f, "CoSimulation", " canHandleVariableCommunicationStepSize=\"true\"",
                    argc - 2, argv + 2);
}

static void write_variable(FILE *f, int vr) {
    const VarInfo *var = &MODEL_VARS[vr];
    const int derivative_of = index_of_derivative(vr);
    fprintf(f, "    <ScalarVariable name=\"%s\" valueReference=\"%d\" causality=\"%s\" "
            "variability=\"%s\"", var->name, vr, CAUSALITY[var->causality], variability(var));
    write_description(f, var);
    fprintf(f, ">\n      <%s", TYPE[var->type]);
    write_value_attributes(f, var);
    if (derivative_of >= 0) fprintf(f, " derivative=\"%d\"", MODEL_STATES[derivative_of] + 1);
    fprintf(f, "/>\n    </ScalarVariable>\n");
}

static void write_unknown(FILE *f, int vr) { /* FMI 2.0 names a variable by its index, 1-based */
    fprintf(f, "      <Unknown index=\"%d\"%s/>\n", vr + 1, dependencies(vr));
}

static void write_structure(FILE *f) {
    fprintf(f, "  <ModelStructure>\n    <Outputs>\n");
    for (int vr = 0; vr < MODEL_N_VARS; vr++)
        if (MODEL_VARS[vr].causality == CAUSALITY_OUTPUT) write_unknown(f, vr);
    fprintf(f, "    </Outputs>\n");
    if (MODEL_N_STATES > 0) { /* the schema wants at least one Unknown in Derivatives */
        fprintf(f, "    <Derivatives>\n");
        for (int i = 0; i < MODEL_N_STATES; i++)
            fprintf(f, "      <Unknown index=\"%d\"/>\n", MODEL_DERIVATIVES[i] + 1);
        fprintf(f, "    </Derivatives>\n");
    }
    fprintf(f, "    <InitialUnknowns>\n");
    for (int vr = 0; vr < MODEL_N_VARS; vr++)
        if (is_initial_unknown(vr)) write_unknown(f, vr);
    fprintf(f, "    </InitialUnknowns>\n  </ModelStructure>\n");
}

static int write_extra_files(int argc, char **argv) {
    (void)argc, (void)argv;
    return 0;
}

#define FIRST_SOURCE 2

#else /* FMI 3.0, Co-Simulation only: the states stay local variables */

static void write_header(FILE *f, int argc, char **argv) {
    (void)argc, (void)argv;
    fprintf(f, "<fmiModelDescription fmiVersion=\"3.0\" modelName=\"%s\" "
            "instantiationToken=\"%s\"\n  description=\"%s\"\n  generationTool=\"linkage-cosim\" "
            "variableNamingConvention=\"flat\">\n", MODEL_IDENTIFIER, MODEL_GUID,
            MODEL_DESCRIPTION);
    fprintf(f, "  <CoSimulation modelIdentifier=\"%s\" canGetAndSetFMUState=\"true\" "
            "canHandleVariableCommunicationStepSize=\"true\" hasEventMode=\"%s\"/>\n",
            MODEL_IDENTIFIER, CLOCKED ? "true" : "false");
}

static void write_variable(FILE *f, int vr) {
    const VarInfo *var = &MODEL_VARS[vr];
    fprintf(f, "    <%s name=\"%s\" valueReference=\"%d\" causality=\"%s\" variability=\"%s\"",
            TYPE[var->type], var->name, vr, CAUSALITY[var->causality], variability(var));
    write_description(f, var);
    write_value_attributes(f, var);
    fprintf(f, "/>\n");
    if (vr == MODEL_N_VARS - 1) /* FMI 3.0 requires one independent variable; see model.h */
        fprintf(f, "    <Float64 name=\"time\" valueReference=\"%d\" causality=\"independent\" "
                "variability=\"continuous\" description=\"Simulation time [s]\"/>\n",
                MODEL_N_VARS);
#ifdef SAMPLE_CLOCK
    if (vr == MODEL_N_VARS - 1) /* its value reference: VR_CLOCK of fmi3_glue.c */
        fprintf(f, "    <Clock name=\"sample_clock\" valueReference=\"%d\" causality=\"input\" "
                "intervalVariability=\"constant\" intervalDecimal=\"%.17g\" "
                "description=\"Ticks at each sample: the outputs are computed from the inputs "
                "of the tick and held until the next\"/>\n", MODEL_N_VARS + 1, SAMPLE_TIME);
#endif
}

static void write_structure(FILE *f) { /* FMI 3.0 names a variable by its value reference */
    fprintf(f, "  <ModelStructure>\n");
    for (int vr = 0; vr < MODEL_N_VARS; vr++)
        if (MODEL_VARS[vr].causality == CAUSALITY_OUTPUT)
            fprintf(f, "    <Output valueReference=\"%d\"%s/>\n", vr, dependencies(vr));
    for (int vr = 0; vr < MODEL_N_VARS; vr++)
        if (is_initial_unknown(vr))
            fprintf(f, "    <InitialUnknown valueReference=\"%d\"%s/>\n", vr, dependencies(vr));
    fprintf(f, "  </ModelStructure>\n");
}

/* sources/buildDescription.xml: the C files that build the binary. */
static int write_extra_files(int argc, char **argv) {
    FILE *f = fopen(argv[2], "w");
    if (!f) {
        perror(argv[2]);
        return 1;
    }
    fprintf(f, "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n"
            "<fmiBuildDescription fmiVersion=\"3.0\">\n"
            "  <BuildConfiguration modelIdentifier=\"%s\">\n"
            "    <SourceFileSet language=\"C99\">\n", MODEL_IDENTIFIER);
    for (int i = 3; i < argc; i++) fprintf(f, "      <SourceFile name=\"%s\"/>\n", argv[i]);
    fprintf(f, "    </SourceFileSet>\n  </BuildConfiguration>\n</fmiBuildDescription>\n");
    return fclose(f) == 0 ? 0 : 1;
}

#define FIRST_SOURCE 3

#endif

int main(int argc, char **argv) {
    FILE *f;
    if (argc < FIRST_SOURCE) {
        fprintf(stderr, FMI_VERSION == 2 ? "usage: %s OUTPUT.xml SOURCE_FILE...\n"
                : "usage: %s OUTPUT.xml BUILD_DESCRIPTION.xml SOURCE_FILE...\n", argv[0]);
        return 2;
    }
    for (int vr = 0; vr < MODEL_N_VARS; vr++) {
        if (!MODEL_VARS[vr].name) {
            fprintf(stderr, "md_gen: value reference %d of " MODEL_IDENTIFIER " has no entry in "
                    "MODEL_VARS\n", vr);
            return 1;
        }
    }
    f = fopen(argv[1], "w");
    if (!f) {
        perror(argv[1]);
        return 1;
    }
    fprintf(f, "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
    write_header(f, argc, argv);
    write_units(f);
    fprintf(f, "  <LogCategories>\n    <Category name=\"logStatusError\"/>\n"
            "  </LogCategories>\n"
            "  <DefaultExperiment startTime=\"0\" stopTime=\"%g\" stepSize=\"%.17g\"/>\n"
            "  <ModelVariables>\n", MODEL_STOP_TIME, DEFAULT_STEP);
    for (int vr = 0; vr < MODEL_N_VARS; vr++) write_variable(f, vr);
    fprintf(f, "  </ModelVariables>\n");
    write_structure(f);
    fprintf(f, "</fmiModelDescription>\n");
    if (fclose(f) != 0) return 1;
    return write_extra_files(argc, argv);
}
