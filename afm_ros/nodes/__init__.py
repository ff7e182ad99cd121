"""
The ROS 2 layer: thin nodes that convert messages at the edge of the pure cores.

Imported before numpy by every node's entry point, so it sets the BLAS/OpenMP thread pools
to one thread (unless the environment already chose): the workcell's nodes share the
machine's cores, their matrices are a few rows, and OpenBLAS keeps idle workers spinning.
Measured on the 2-core machine over a 440-tick run: the SMC controller's second OpenBLAS
thread burned 2.3 s of CPU while the plant's physics needed 1.8 s (benchmarks/README.md).
"""
import os

#: Thread-pool variables read when numpy's BLAS loads; a value the user set is kept.
SINGLE_THREAD_POOLS = ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS')

for _variable in SINGLE_THREAD_POOLS:
    os.environ.setdefault(_variable, '1')
