"""`servoloop stats --prometheus` scraped over real HTTP and parsed with the Prometheus
project's own Python parser (prometheus_client.openmetrics), against a real daemon."""

import os
import socket
import subprocess
import time
import urllib.request

from prometheus_client.openmetrics.parser import text_string_to_metric_families

import servoloop_client as sc
from conftest import servoloop_bin

HOME = [0.3, 0.2, -0.3, 0.4, 0.9, 0.2]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def scrape(url: str, timeout: float = 10.0) -> tuple:
    deadline = time.monotonic() + timeout
    while True:
        try:
            with urllib.request.urlopen(url, timeout=2) as r:
                return r.headers["Content-Type"], r.read().decode()
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.05)


def test_metrics_page_parses_and_matches_the_status(daemon, prefix):
    client = sc.Client(iceoryx_prefix=prefix)
    # Serve the daemon for a while, with one bad twist (NaN) to count.
    for k in range(300):
        client.publish_joint_state(HOME)
        if k == 100:
            client.send_twist([float("nan"), 0.0, 0.0], [0.0, 0.0, 0.0])
        time.sleep(0.001)
    port = free_port()
    metrics = subprocess.Popen(
        [servoloop_bin(), "stats", "--iceoryx-prefix", prefix, "--prometheus", f"127.0.0.1:{port}"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env={**os.environ, "RUST_LOG": "warn"})
    try:
        # Keep the daemon fresh while scraping.
        status = None
        for _ in range(200):
            client.publish_joint_state(HOME)
            status = client.latest_status() or status
            time.sleep(0.001)
        content_type, page = scrape(f"http://127.0.0.1:{port}/metrics")
        assert status is not None
    finally:
        metrics.terminate()
        metrics.wait(timeout=10)
    assert content_type.startswith("application/openmetrics-text")
    families = {f.name: f for f in text_string_to_metric_families(page)}

    def value(name, **labels):
        for s in families[name].samples:
            if all(s.labels.get(k) == v for k, v in labels.items()) and s.name.endswith(("_total", name)):
                return s.value
        raise KeyError((name, labels))

    assert families["servoloop_ticks"].type == "counter"
    assert value("servoloop_ticks") > 100
    assert value("servoloop_up") == 1.0
    assert value("servoloop_contract_version") == sc.CONTRACT_VERSION
    assert value("servoloop_rejected_messages", channel="twist_command") == 1
    assert value("servoloop_rejected_messages", channel="joint_state") == 0
    # Contract v4: the pose channel, the hard stops, the pose error (no pose in force: -1).
    assert value("servoloop_rejected_messages", channel="pose_command") == status.rejected_pose == 0
    assert value("servoloop_hard_stops") == status.hard_stops
    assert value("servoloop_pose_error_meters") == status.pose_error_linear == -1.0
    assert value("servoloop_pose_error_radians") == status.pose_error_angular == -1.0
    # Contract v6: the default robot's body is checked against itself; the counters and
    # the nearest distance come from the same status (the distance may move between
    # the scrape and the read only if the arm moves, and HOME is held still).
    assert value("servoloop_collision_limited_ticks") == status.collision_limited_ticks
    assert value("servoloop_tool_speed_limited_ticks") == status.tool_speed_limited_ticks
    assert value("servoloop_min_pair_kind") == status.min_pair_kind
    assert abs(value("servoloop_min_distance_meters") - status.min_distance) < 1e-9
    # Contract v7: no obstacle table was published.
    assert value("servoloop_rejected_messages", channel="obstacles") == status.rejected_obstacles == 0
    assert value("servoloop_obstacle_tables") == status.obstacle_tables == 0
    assert value("servoloop_dynamic_obstacles") == status.dynamic_obstacles == 0
    # Contract v8: the joint states published were answered (the status was read before
    # the scrape, so the scrape's count is at least its); the clocked mode never falls back.
    assert value("servoloop_joint_states", answer="answered") >= status.samples_answered > 100
    assert value("servoloop_wake_state") == status.wake_state == sc.WAKE_STATE_AS_CONFIGURED
    assert value("servoloop_wake_fallbacks") == status.wake_fallbacks == 0
    # Contract v9: the default recorder is the black box, and it keeps up.
    assert value("servoloop_recorder") == status.recorder == sc.RECORDER_BLACK_BOX
    assert value("servoloop_records_dropped") == status.records_dropped == 0
    assert value("servoloop_record_write_failures") == status.record_write_failures == 0
    # Contract v10: HOME held still says nothing about the lag: no estimate (-1), no
    # confidence.
    assert value("servoloop_lag_seconds") == status.lag == -1.0
    assert value("servoloop_lag_dead_time_seconds") == status.lag_dead_time == -1.0
    assert value("servoloop_lag_time_constant_seconds") == status.lag_time_constant == -1.0
    assert value("servoloop_lag_confidence") == status.lag_confidence == 0.0
    for name in ["servoloop_rejected_foreign_source", "servoloop_send_failures",
                 "servoloop_notify_failures", "servoloop_receive_failures", "servoloop_missed_periods",
                 "servoloop_joint_state_arrivals", "servoloop_hard_stops",
                 "servoloop_collision_limited_ticks", "servoloop_tool_speed_limited_ticks",
                 "servoloop_obstacle_tables", "servoloop_joint_states", "servoloop_wake_fallbacks",
                 "servoloop_records_dropped", "servoloop_record_write_failures"]:
        assert families[name].type == "counter", name
    for name in ["servoloop_status_code", "servoloop_sigma_min", "servoloop_damping", "servoloop_scale",
                 "servoloop_joint_state_period_seconds", "servoloop_clock_drift_ppm",
                 "servoloop_pose_error_meters", "servoloop_pose_error_radians",
                 "servoloop_min_distance_meters", "servoloop_min_pair_kind", "servoloop_dynamic_obstacles",
                 "servoloop_wake_state", "servoloop_recorder", "servoloop_lag_seconds",
                 "servoloop_lag_dead_time_seconds", "servoloop_lag_time_constant_seconds",
                 "servoloop_lag_confidence"]:
        assert families[name].type == "gauge", name
    # The shipped default, the phase lock, learns the joint-state period (contract v3):
    # this client's, about 1 ms (its sleeps of 1 ms plus the work around them); the fit
    # moves by well under 1 us between the status read and the scrape.
    assert status.phase_lock == 1
    assert abs(value("servoloop_joint_state_period_seconds") - status.joint_state_period) < 1e-5
    assert 0.9e-3 < status.joint_state_period < 2e-3
    # A scrape and a status read moments apart: sigma_min at HOME does not move.
    assert abs(value("servoloop_sigma_min") - status.sigma_min) < 1e-9
    active = {s.labels["status"]: s.value for s in families["servoloop_status_active"].samples}
    assert set(active) == set(sc.STATUS_NAMES.values()) - {"OK"}
    lat = families["servoloop_latency_seconds"]
    assert lat.type == "summary"
    stages = {s.labels["stage"] for s in lat.samples}
    assert stages == set(sc.LATENCY_NAMES)
    for stage in stages:
        q = {s.labels["quantile"]: s.value for s in lat.samples
             if s.labels.get("stage") == stage and "quantile" in s.labels}
        assert list(q) == ["0.5", "0.99", "0.999", "1.0"], (stage, q)
        count = [s.value for s in lat.samples if s.name.endswith("_count") and s.labels["stage"] == stage]
        if stage == "spin":
            # Recorded by predictive mode only: empty under the phase lock.
            assert count == [0] and set(q.values()) == {0.0}, (stage, q)
            continue
        if stage == "prediction_error":
            # The phase lock's: how far each stamp fell from its prediction (this client
            # sleeps its period with the OS timer's jitter: up to a millisecond).
            assert count and count[0] > 100, stage
            assert 0 <= q["0.5"] <= q["0.99"] <= q["0.999"] <= q["1.0"] < 0.01, (stage, q)
            continue
        assert 0 < q["0.5"] <= q["0.99"] <= q["0.999"] <= q["1.0"] < 60, (stage, q)
        assert count and count[0] > 100, stage


def test_metrics_without_a_daemon_say_down(prefix):
    port = free_port()
    metrics = subprocess.Popen(
        [servoloop_bin(), "stats", "--iceoryx-prefix", prefix, "--prometheus", f"127.0.0.1:{port}"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env={**os.environ, "RUST_LOG": "warn"})
    try:
        _, page = scrape(f"http://127.0.0.1:{port}/metrics")
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/other", timeout=2) as r:
            raise AssertionError(f"expected 404, got {r.status}")
    except urllib.error.HTTPError as e:
        assert e.code == 404
    finally:
        metrics.terminate()
        metrics.wait(timeout=10)
    families = {f.name: f for f in text_string_to_metric_families(page)}
    assert [s.value for s in families["servoloop_up"].samples] == [0.0]
