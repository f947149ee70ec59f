"""What the commands do, as functions: identification experiments and their estimators,
the design of a model file, the FMU's linearization, the paper pipeline, campaigns.  No
argparse: ``cosim.cli`` parses, these run."""
