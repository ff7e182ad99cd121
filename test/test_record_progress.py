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

"""When the recorder's progress reports are due (the plant's backpressure), without ROS."""
from afm_ros.nodes.record_progress import (
    PROGRESS_PERIOD,
    PROGRESS_REPEAT,
    PROGRESS_STEP,
    ProgressReports,
)


def _sent(counts, at=10.0, received=None):
    reports = ProgressReports()
    reports.sent(at, counts, sum(counts) if received is None else received)
    return reports


def test_the_first_report_is_due_at_once():
    assert ProgressReports().due(0.0, [0, 0], idle=False)
    assert ProgressReports().unreported(1) and not ProgressReports().unreported(0)


def test_never_twice_within_the_period():
    reports = _sent([1, 1])
    assert not reports.due(10.0 + 0.5 * PROGRESS_PERIOD, [1 + PROGRESS_STEP, 1], idle=True)


def test_a_busy_recorder_reports_every_step_of_a_topic():
    reports = _sent([100, 100])
    t = 10.0 + 2 * PROGRESS_PERIOD
    assert not reports.due(t, [100 + PROGRESS_STEP - 1, 100], idle=False)
    assert reports.due(t, [100, 100 + PROGRESS_STEP], idle=False)


def test_an_idle_recorder_reports_what_it_wrote_since():
    reports = _sent([100, 100])
    t = 10.0 + 2 * PROGRESS_PERIOD
    assert reports.due(t, [101, 100], idle=True)
    assert not reports.due(t, [100, 100], idle=True)  # nothing new: not before the repeat


def test_unchanged_counts_are_repeated_after_the_repeat_interval():
    reports = _sent([5])
    assert not reports.due(10.0 + 0.9 * PROGRESS_REPEAT, [5], idle=True)
    assert reports.due(10.0 + 1.01 * PROGRESS_REPEAT, [5], idle=False)


def test_a_new_topic_is_reported_at_once():
    reports = _sent([5])
    assert reports.due(10.0 + 2 * PROGRESS_PERIOD, [5, 0], idle=False)


def test_unreported_counts_the_messages_since_the_last_report():
    reports = _sent([3, 4], received=7)
    assert not reports.unreported(7) and reports.unreported(8)
