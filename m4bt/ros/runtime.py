"""One rclpy context with one node, spun by a ``SingleThreadedExecutor`` in a background thread.

A ``SingleThreadedExecutor`` is used on purpose: Jazzy's ``MultiThreadedExecutor`` showed
tail latencies of a second on large messages (1 MB costmaps). Each runtime has its own
``rclpy.Context``, so a process can hold several and never touches rclpy's global one.
Prepare the DDS environment first (:mod:`m4bt.ros.environment`).
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Sequence
from types import TracebackType

import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

log = logging.getLogger(__name__)


class RosRuntime:
    """``with RosRuntime("name") as ros:`` gives ``ros.node``, spinning until the block ends.

    Callbacks of ``ros.node`` run in the runtime's thread, one at a time. rclpy installs no
    signal handlers here: the program that owns the runtime decides what Ctrl-C does.
    With ``spin_in_background`` False no thread is started: the owner spins with
    :meth:`spin_once`, so that callbacks run in its own thread. ``arguments`` are
    command-line arguments for ROS: a ``--ros-args`` section with remappings
    (``-r cmd_vel:=/robot/cmd_vel``), parameters (``-p name:=value``) or a parameter file
    (``--params-file FILE``) applies to the node; None reads them from ``sys.argv``.

    A callback that raises ends the background thread: the error is kept in :attr:`failure`,
    logged with its traceback, and ``on_failure`` is called (``m4bt ros`` nodes pass their stop
    event, so the node stops its hardware and exits with status 3 instead of living on deaf).
    """

    def __init__(
        self,
        node_name: str,
        spin_period_s: float = 0.1,
        shutdown_timeout_s: float = 5.0,
        arguments: Sequence[str] | None = None,
        spin_in_background: bool = True,
        on_failure: Callable[[], None] | None = None,
    ) -> None:
        self.failure: BaseException | None = None
        """The error that ended the background thread (a callback raised), else None."""
        self._on_failure = on_failure
        self.context = Context()
        rclpy.init(
            args=None if arguments is None else list(arguments),
            context=self.context,
            signal_handler_options=SignalHandlerOptions.NO,
        )
        try:
            self.node = Node(node_name, context=self.context)
            self.executor = SingleThreadedExecutor(context=self.context)
            self.executor.add_node(self.node)
        except BaseException:
            self.context.try_shutdown()
            raise
        self._spin_period_s = spin_period_s
        self._shutdown_timeout_s = shutdown_timeout_s
        self._stopping = threading.Event()
        self._thread: threading.Thread | None = None
        if spin_in_background:
            self._thread = threading.Thread(target=self._spin, name=f"ros-{node_name}", daemon=True)
            self._thread.start()

    def _spin(self) -> None:
        try:
            while not self._stopping.is_set() and self.context.ok():
                self.executor.spin_once(timeout_sec=self._spin_period_s)
        except ExternalShutdownException:
            return
        except Exception as error:  # a callback raised: nothing more would be heard or sent
            self.failure = error
            log.exception("a callback of node %s raised; it stops", self.node.get_name())
            if self._on_failure is not None:
                self._on_failure()

    def spin_once(self, timeout_s: float) -> None:
        """Run the next ready callback, waiting at most ``timeout_s`` (without a background thread)."""
        if self._thread is not None:
            raise RuntimeError("this runtime spins in its own thread")
        try:
            self.executor.spin_once(timeout_sec=timeout_s)
        except ExternalShutdownException:
            return

    def close(self) -> None:
        """Stop spinning, destroy the node and shut the context down (bounded by ``shutdown_timeout_s``)."""
        self._stopping.set()
        if self._thread is not None:
            self._thread.join(timeout=self._shutdown_timeout_s)
        self.executor.shutdown(timeout_sec=self._shutdown_timeout_s)
        self.node.destroy_node()
        self.context.try_shutdown()

    def __enter__(self) -> RosRuntime:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.close()
