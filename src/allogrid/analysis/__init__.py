"""Analyses of a finished run that back figures of the docs (``allogrid error-budget``,
``train-fit``, ``extrapolation-spread``, ``ablate``). They read the run's own files: the
sequences folders (horizon and sizes from their ``meta.json``) and the trained models; they
print what they measure and write nothing the workflow reads."""
