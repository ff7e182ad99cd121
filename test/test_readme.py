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

"""The README's topic table is the contract in afm_ros/topics.py, not a copy that drifts."""
from rosutil import REPO_ROOT

from afm_ros.topics import markdown_table


def test_readme_topic_table_is_the_contract():
    text = (REPO_ROOT / 'README.md').read_text()
    start = text.index('<!-- BEGIN TOPIC TABLE -->') + len('<!-- BEGIN TOPIC TABLE -->')
    end = text.index('<!-- END TOPIC TABLE -->')
    assert text[start:end].strip() == markdown_table().strip()
