"""The ROS-graph tests' one client, and the node processes they start.

:class:`RosClient` owns an rclpy context and node in one ROS domain, spun by a thread of its own.  It subscribes to
named topics and records their messages (with the header stamp, or for a message without a header the newest
/clock it handled), publishes (once, or a held command at a steady rate), calls services, and waits on the event
a test stands on: a matched publisher or subscription, a message, the simulation clock, a future, a file, a
process's exit.  Every wait has a timeout of wall time that fails with what was awaited.

The ``ros_client`` fixture (test/conftest.py) makes clients for one test; the node tests' module fixtures
(support/sim_node.py, test/nodes/) and bench/bench_node.py make their own.  ros_domain(), node_env(),
start_node() and stop_node() are the node processes' domain, environment, start and stop.  Nothing here imports
rclpy until a client is made, so conftest can import this module where ROS is not installed.
"""
from __future__ import annotations

import contextlib
import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections import Counter, defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
POLL_S = 0.02  # s: how often a wait re-tests what no message signals (a file, a process, a matched count)
SPIN_S = 0.05  # s: the executor's wait for work in one turn


def ros_domain(base: int) -> int:
    """The ROS_DOMAIN_ID a test uses: its base shifted by POLIBOT_TEST_DOMAIN_SHIFT (default 0), so up to ten
    checkouts can run their ROS tests at once on one machine (shifts 0-9; bases are 10 apart); kept within
    Fast DDS's 0-232 range."""
    return (base + int(os.environ.get("POLIBOT_TEST_DOMAIN_SHIFT", "0"))) % 233


def node_env(domain_id: int) -> dict:
    """A node process's environment: its ROS domain, discovery on this host only, output unbuffered, the
    repository first on PYTHONPATH."""
    return dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                RCUTILS_LOGGING_BUFFERED_STREAM="0", PYTHONUNBUFFERED="1",
                PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))


def ros_params(**params) -> list[str]:
    """``name:=value`` items for start_node(), booleans in YAML's lower case."""
    return [f"{k}:={str(v).lower() if isinstance(v, bool) else v}" for k, v in params.items()]


def start_node(name: str, log: Path, domain_id: int, params=(), **popen) -> subprocess.Popen:
    """``python -m polibot_sim.nodes.<name> --ros-args -p <param> ...`` in *domain_id*, stdout and stderr to *log*.
    The process carries ``log_handle``, ``log_path`` and ``node_name`` (for stop_node() and failure messages)."""
    fh = open(log, "w")
    args = [a for p in params for a in ("-p", p)]
    proc = subprocess.Popen([sys.executable, "-m", f"polibot_sim.nodes.{name}", "--ros-args", *args], cwd=ROOT,
                            env=node_env(domain_id), stdout=fh, stderr=subprocess.STDOUT, **popen)
    proc.log_handle, proc.log_path, proc.node_name = fh, Path(log), name
    return proc


def stop_node(proc, log_handle, log, tail: int = 3000):
    """SIGINT a node started by a test, SIGKILL it after 10 s; close and print the tail of its log.
    Returns its exit status (None when it had to be killed)."""
    proc.send_signal(signal.SIGINT)
    try:
        rc = proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        rc = None
    log_handle.close()
    print(log.read_text()[-tail:])
    return rc


def _text(what) -> str:
    return what() if callable(what) else str(what)


def wait_for(cond, timeout: float, what, poll: float = POLL_S, fail: bool = True) -> bool:
    """Until ``cond()`` holds, tested every *poll* s.  Past *timeout* s of wall time: an AssertionError naming
    *what* (a string, or a callable giving one then), or False with ``fail=False``."""
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() >= end:
            if fail:
                raise AssertionError(f"not within {timeout:g} s of wall time: {_text(what)}")
            return False
        time.sleep(poll)
    return True


def wait_for_text(path: Path, text: str, timeout: float, proc=None) -> None:
    """Until the file *path* holds *text* (a node's log line); fails at once, with the file's tail, when *proc*
    exits first."""
    path = Path(path)

    def tail() -> str:
        return path.read_text(errors="replace")[-3000:] if path.exists() else "(no file)"

    def seen() -> bool:
        if path.exists() and text in path.read_text(errors="replace"):
            return True
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"{getattr(proc, 'node_name', 'the process')} exited (rc {proc.poll()}) before "
                                 f"{text!r} was in {path.name}:\n{tail()}")
        return False
    wait_for(seen, timeout, lambda: f"{text!r} in {path}:\n{tail()}")


def stamp_s(stamp) -> float:
    """A builtin_interfaces/Time in seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


_ENV_LOCK = threading.Lock()


@contextlib.contextmanager
def _discovery_env(domain_id: int):
    """ROS_DOMAIN_ID and discovery on this host only while a context starts (rcl reads them then), as the nodes
    under test have them (node_env); the process's environment as it was afterwards."""
    names = ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")
    want = {"ROS_DOMAIN_ID": str(domain_id), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    with _ENV_LOCK:
        before = {k: os.environ.get(k) for k in names}
        for k in names:
            if before[k] != want[k]:
                os.environ[k] = want[k]
        try:
            yield
        finally:
            for k, v in before.items():
                if os.environ.get(k) != v:
                    if v is None:
                        del os.environ[k]
                    else:
                        os.environ[k] = v


class RosClient:
    """A client node in its own rclpy context, spun by a thread; usable as a context manager (close() at the end).

    Records: ``msgs[topic]`` is a list of ``(t, msg)`` in arrival order (t: the header stamp, or the newest /clock
    handled for a message without a header, whose publication times source_times() gives); ``counts[topic]``;
    ``latest[topic]``, the newest t.  All are guarded
    by ``lock`` (an RLock); ``cond`` (on that lock) is notified at every message and at every turn of the executor.
    """

    def __init__(self, domain_id: int, name: str = "polibot_test_client"):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        self.rclpy, self.domain_id = rclpy, domain_id
        self.ctx = rclpy.Context()
        with _discovery_env(domain_id):
            rclpy.init(context=self.ctx, domain_id=domain_id)
            self.node = rclpy.create_node(name, context=self.ctx)
        self.lock = threading.RLock()
        self.cond = threading.Condition(self.lock)
        self.msgs: dict[str, list] = defaultdict(list)
        self.counts: Counter = Counter()
        self.latest: dict[str, float] = {}
        self.clock = -1.0  # the newest /clock handled (track_clock), s
        self.clock_walls: list[tuple[int, float]] = []  # (the publisher's source timestamp of a /clock, ns; its t)
        self.sources: dict[str, list[int]] = defaultdict(list)  # headerless topics: each message's source timestamp
        self.spins = self.idle_spins = self._handled = 0
        self.pubs: dict = {}
        self._held = None  # (publisher, msg, period s, wrap)
        self._send_cond = threading.Condition()
        self.sends, self.last_sent_wall = 0, None  # held sends so far; time.time_ns() of the last one
        self.max_send_gap = 0.0  # the longest wall time between two sends of the command held now, s
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self._running = True
        self._threads = [threading.Thread(target=self._spin, daemon=True),
                         threading.Thread(target=self._send, daemon=True)]
        for th in self._threads:
            th.start()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -- recording ------------------------------------------------------------------------------------------------
    def subscribe(self, topic: str, typ, qos=10, keep: str = "msg", on_message=None):
        """Record every message on *topic*: ``keep`` 'msg' keeps (t, msg), 'stamp' (t, None), 'count' only the
        count and the newest t.  ``on_message(msg)``, if given, runs first, under the lock.  Subscriptions may be
        added while the client spins (a late subscriber).  Returns the subscription."""
        if "header" in typ.get_fields_and_field_types():
            def cb(msg):
                with self.cond:
                    if on_message is not None:
                        on_message(msg)
                    self._record(topic, stamp_s(msg.header.stamp), msg, keep)
        else:
            def cb(msg, info):  # no header: the newest /clock handled, and the publisher's source timestamp
                with self.cond:
                    if on_message is not None:
                        on_message(msg)
                    if keep != "count":
                        self.sources[topic].append(info["source_timestamp"])
                    self._record(topic, self.clock, msg, keep)
        return self.node.create_subscription(typ, topic, cb, qos)

    def source_times(self, topic: str):
        """The simulation time at which each recorded message of a headerless *topic* was published: its source
        timestamp (the publisher's wall clock) placed between the /clock messages' source timestamps (track_clock),
        linearly.  A loaded client's own clock lags and stamps a backlog with one time; the publisher's stamps do
        not, and /clock messages the client dropped only widen the interpolation."""
        import numpy as np
        with self.lock:
            src = np.array(self.sources[topic], dtype=float)
            walls = np.array(self.clock_walls, dtype=float).reshape(-1, 2)
        walls = walls[np.argsort(walls[:, 0], kind="stable")]
        return np.interp(src, walls[:, 0], walls[:, 1])

    def track_clock(self, qos=10, keep: str = "msg"):
        """Subscribe to /clock: ``clock`` follows the newest message handled, recorded as a topic (see subscribe())
        and in ``clock_walls`` with the publisher's source timestamp."""
        from rosgraph_msgs.msg import Clock

        def cb(msg, info):
            t = stamp_s(msg.clock)
            with self.cond:
                self.clock = t
                self.clock_walls.append((info["source_timestamp"], t))
                self._record("/clock", t, msg, keep)
        return self.node.create_subscription(Clock, "/clock", cb, qos)

    def _record(self, topic: str, t: float, msg, keep: str) -> None:  # under the lock
        if keep != "count":
            self.msgs[topic].append((t, msg if keep == "msg" else None))
        self.counts[topic] += 1
        if t > self.latest.get(topic, -math.inf):
            self.latest[topic] = t
        self._handled += 1
        self.cond.notify_all()

    def messages(self, topic: str) -> list:
        """A copy of msgs[topic]."""
        with self.lock:
            return list(self.msgs[topic])

    def window(self, topic: str, t0: float, t1: float) -> list:
        """The (t, msg) of *topic* with t0 <= t <= t1."""
        with self.lock:
            return [(t, m) for t, m in self.msgs[topic] if t0 <= t <= t1]

    def now(self) -> float:
        return self.clock

    # -- publishing and services ----------------------------------------------------------------------------------
    def publisher(self, topic: str, typ, qos=10):
        """A publisher on *topic* (made once; held commands go out through it)."""
        if topic not in self.pubs:
            self.pubs[topic] = self.node.create_publisher(typ, topic, qos)
        return self.pubs[topic]

    def publish(self, topic: str, msg) -> None:
        self.pubs[topic].publish(msg)

    def hold(self, topic: str, msg, rate_hz: float = 50.0, wrap=None) -> None:
        """Publish *msg* on *topic* (its publisher() made first) every 1/rate_hz s of wall time, as a teleop holds a
        command, until release() or the next hold(); what is sent is ``wrap(msg)`` when given, built at each send
        (so *msg* may be changed in place).  Returns once it has been sent."""
        pub = self.pubs[topic]
        with self._send_cond:
            self._held, n = (pub, msg, 1.0 / rate_hz, wrap), self.sends
            self.max_send_gap, self.last_sent_wall = 0.0, None
            self._send_cond.notify_all()  # the sender sends it now
            sent = self._send_cond.wait_for(lambda: self.sends > n or not self._running, timeout=10.0)
        assert sent and self._running, f"the held command on {topic} was not sent within 10 s"

    def release(self):
        """Stop the held command; returns the wall time (time.time_ns()) of the last send, None when nothing was
        ever sent.  The sender publishes under the same lock, so no send can follow."""
        with self._send_cond:
            self._held = None
            return self.last_sent_wall

    def service(self, srv_type, name: str, qos=None):
        """A client of the service *name* (*qos*: e.g. a queue as deep as a burst of calls)."""
        return self.node.create_client(srv_type, name, **({} if qos is None else {"qos_profile": qos}))

    def call(self, cli, request, timeout: float = 10.0, service_timeout: float = 5.0):
        """One call, its response; fails when the service is not there or gives no answer in time."""
        assert cli.wait_for_service(timeout_sec=service_timeout), f"no service {cli.service_name}"
        fut = cli.call_async(request)
        self.wait_futures([fut], timeout, f"an answer from {cli.service_name}")
        return fut.result()

    # -- waiting --------------------------------------------------------------------------------------------------
    def wait_for(self, cond, timeout: float = 30.0, what="", fail: bool = True) -> bool:
        """Until ``cond()`` holds, tested under the lock at every message and every turn of the executor (and
        every POLL_S s for what no message signals).  Past *timeout* s of wall time: an AssertionError naming *what*
        (a string, or a callable giving one then), or False with ``fail=False``."""
        end = time.monotonic() + timeout
        with self.cond:
            while not cond():
                left = end - time.monotonic()
                if left <= 0:
                    if fail:
                        raise AssertionError(f"not within {timeout:g} s of wall time: {_text(what)}")
                    return False
                self.cond.wait(min(left, POLL_S))
        return True

    def wait_message(self, topic: str, after: float = -math.inf, timeout: float = 30.0) -> None:
        """Until a message on *topic* with t >= *after* has been handled."""
        self.wait_for(lambda: self.latest.get(topic, -math.inf) >= after, timeout,
                      lambda: f"no {topic} at or after t = {after:.3g} s (newest {self.latest.get(topic)})")

    def wait_clock(self, t: float, timeout: float = 30.0) -> None:
        """Until the newest /clock handled is at or past *t* (track_clock())."""
        self.wait_for(lambda: self.clock >= t, timeout,
                      lambda: f"simulation time stuck at {self.clock} s (waiting for {t} s)")

    def wait_matched(self, *endpoints, n: int = 1, timeout: float = 30.0) -> None:
        """Until every publisher has *n* matched subscriptions and every subscription *n* matched publishers."""
        def count(e):
            return e.get_subscription_count() if hasattr(e, "get_subscription_count") else e.get_publisher_count()
        self.wait_for(lambda: all(count(e) >= n for e in endpoints), timeout,
                      lambda: "matched: " + ", ".join(f"{e.topic_name} {count(e)}/{n}" for e in endpoints))

    def wait_futures(self, futs, timeout: float, what: str = "futures done") -> None:
        """Until every future is done (each one counts itself and wakes the wait when it is)."""
        done = [0]

        def one(_fut):
            with self.cond:
                done[0] += 1
                self.cond.notify_all()
        for f in futs:
            f.add_done_callback(one)
        self.wait_for(lambda: done[0] >= len(futs), timeout,
                      lambda: f"{what}: {sum(f.done() for f in futs)} of {len(futs)} done")

    def wait_idle(self, timeout: float = 10.0) -> None:
        """Until the executor has waited a whole turn (SPIN_S) with nothing to handle: every message that had
        reached this client's queues has been handled."""
        n = self.idle_spins
        self.wait_for(lambda: self.idle_spins > n, timeout, "the client's executor idle for one turn")

    # -- the threads ----------------------------------------------------------------------------------------------
    def _spin(self) -> None:
        while self._running and self.ctx.ok():
            n, t0 = self._handled, time.monotonic()
            self.executor.spin_once(timeout_sec=SPIN_S)
            with self.cond:
                self.spins += 1
                if self._handled == n and time.monotonic() - t0 >= SPIN_S:
                    self.idle_spins += 1
                self.cond.notify_all()

    def _send(self) -> None:
        with self._send_cond:
            while self._running:
                held = self._held
                if held is not None:
                    pub, msg, period, wrap = held
                    pub.publish(msg if wrap is None else wrap(msg))
                    now = time.time_ns()
                    if self.last_sent_wall is not None:
                        self.max_send_gap = max(self.max_send_gap, (now - self.last_sent_wall) * 1e-9)
                    self.last_sent_wall = now
                    self.sends += 1
                    self._send_cond.notify_all()
                # the held command's period (its rate, not a wait for anything); hold(), release(), close() wake it
                self._send_cond.wait(held[2] if held is not None else 1.0)

    def close(self) -> None:
        """Stop the threads, destroy the node, shut the context down."""
        if not self._running:
            return
        with self._send_cond:
            self._running = False
            self._send_cond.notify_all()
        for th in self._threads:
            th.join(timeout=2)
        self.node.destroy_node()
        self.rclpy.shutdown(context=self.ctx)
