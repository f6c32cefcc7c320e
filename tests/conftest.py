import os

# as in the command line: one BLAS thread (see diffsim_guide/cli.py), set before numpy loads
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
