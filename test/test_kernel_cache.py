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

"""The compiled-kernel cache is keyed by every kernel source (numba tracks one file only)."""
import shutil

import afm_ros.model as model


def test_cache_folder_changes_when_any_kernel_source_changes(tmp_path, monkeypatch):
    for name in model.KERNEL_SOURCES:
        shutil.copy(model._HERE / name, tmp_path / name)
    monkeypatch.setattr(model, '_HERE', tmp_path)
    monkeypatch.setenv('NUMBA_CACHE_DIR', str(tmp_path / 'cache'))
    first = model.kernel_cache_dir()
    assert first.parent == tmp_path / 'cache' and first.name.startswith('numba-')
    assert model.kernel_cache_dir() == first  # stable for unchanged sources
    seen = {first}
    for name in model.KERNEL_SOURCES:
        with open(tmp_path / name, 'a') as f:
            f.write('\n# edited\n')
        folder = model.kernel_cache_dir()
        assert folder not in seen, name  # an edit of any kernel file gives a fresh cache
        seen.add(folder)


def test_the_running_kernels_use_the_keyed_cache():
    import numba
    assert numba.config.CACHE_DIR == str(model.kernel_cache_dir())
