# Copyright 2026 afm_ros contributors
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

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
