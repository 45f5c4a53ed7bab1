"""The one place that uses rclpy internals (not its public API); everything else uses rclpy's API.

Why internals: ``SingleThreadedExecutor`` rebuilds, in Python, a wait set of every entity of
the node for every message it handles; on the lock-step loop that costs more than the step
itself, and the recorder would wake once per message. What is used, all from rclpy 7.1 (Jazzy):

- ``rclpy.impl.implementation_singleton.rclpy_implementation.WaitSet`` (the C++ wait set:
  ``WaitSet(n_subscriptions, n_guard_conditions, n_timers, n_clients, n_services, n_events,
  context_handle)``, ``clear_entities``, ``add_subscription``, ``add_guard_condition``,
  ``wait(timeout_ns)``, ``get_ready_entities("subscription")``);
- ``Subscription.handle.take_message(msg_type, raw) -> (message, info) or None``;
- ``rclpy.signals.SignalHandlerGuardCondition`` (what the executor waits on so that SIGINT /
  SIGTERM wake it);
- a ``CallbackGroup`` subclass whose ``can_execute`` is False: the executor never runs or waits
  on its entities;
- ``Subscription.handle.pointer`` (the address of the ``rcl_subscription_t``) and, through
  ctypes, ``rcl_take_serialized_message`` of ``librcl.so`` and ``rcutils_uint8_array_init`` /
  ``rcutils_get_default_allocator`` of ``librcutils.so``: rclpy's ``take_message`` drops the
  publisher's GID of ``rmw_message_info_t``, which :func:`take_with_publisher` returns
  (the plant and the recorder accept the loop's messages only from the writers they pinned).

``tests/test_rclpy_adapter.py`` exercises each of them and fails naming the one that changed.
"""
import ctypes
import functools
import os
import sys
from contextlib import ExitStack

from rclpy.callback_groups import CallbackGroup
from rclpy.executors import ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.serialization import deserialize_message
from rclpy.signals import SignalHandlerGuardCondition


def take(subscription, raw=None):
    """The next message of `subscription` as ``(message, info)``, or None if none is there.

    Parameters
    ----------
    subscription : rclpy.subscription.Subscription
    raw : bool, optional
        Serialized bytes instead of a message object (default: the subscription's own setting).
    """
    with subscription.handle:
        return subscription.handle.take_message(subscription.msg_type,
                                                subscription.raw if raw is None else raw)


#: Bytes of a DDS GID in ``rmw_gid_t`` (rmw Jazzy: ``RMW_GID_STORAGE_SIZE``).
GID_SIZE = 16


class _Gid(ctypes.Structure):
    _fields_ = [("implementation_identifier", ctypes.c_char_p), ("data", ctypes.c_uint8 * GID_SIZE)]


class _MessageInfo(ctypes.Structure):
    # rmw/types.h (Jazzy): rmw_message_info_t
    _fields_ = [("source_timestamp", ctypes.c_int64), ("received_timestamp", ctypes.c_int64),
                ("publication_sequence_number", ctypes.c_uint64), ("reception_sequence_number", ctypes.c_uint64),
                ("publisher_gid", _Gid), ("from_intra_process", ctypes.c_bool)]


class _Allocator(ctypes.Structure):
    _fields_ = [("allocate", ctypes.c_void_p), ("deallocate", ctypes.c_void_p), ("reallocate", ctypes.c_void_p),
                ("zero_allocate", ctypes.c_void_p), ("state", ctypes.c_void_p)]


class _SerializedMessage(ctypes.Structure):
    # rcutils_uint8_array_t = rmw_serialized_message_t = rcl_serialized_message_t
    _fields_ = [("buffer", ctypes.POINTER(ctypes.c_uint8)), ("buffer_length", ctypes.c_size_t),
                ("buffer_capacity", ctypes.c_size_t), ("allocator", _Allocator)]


@functools.cache
def _rcl_libraries():
    # The venv's own copies (the ROS wheels put them in <prefix>/lib), else the loader's path.
    prefix = os.path.join(sys.prefix, "lib")
    if os.path.exists(os.path.join(prefix, "librcl.so")):
        rcl, rcutils = (ctypes.CDLL(os.path.join(prefix, name)) for name in ("librcl.so", "librcutils.so"))
    else:
        rcl, rcutils = ctypes.CDLL("librcl.so"), ctypes.CDLL("librcutils.so")
    rcl.rcl_take_serialized_message.argtypes = [ctypes.c_void_p, ctypes.POINTER(_SerializedMessage),
                                                ctypes.POINTER(_MessageInfo), ctypes.c_void_p]
    rcl.rcl_take_serialized_message.restype = ctypes.c_int
    rcutils.rcutils_get_default_allocator.restype = _Allocator
    rcutils.rcutils_uint8_array_init.argtypes = [ctypes.POINTER(_SerializedMessage), ctypes.c_size_t,
                                                 ctypes.POINTER(_Allocator)]
    rcutils.rcutils_uint8_array_init.restype = ctypes.c_int
    return rcl, rcutils


#: rcl's return codes used here (rcl/types.h).
_RCL_RET_OK = 0
_RCL_RET_SUBSCRIPTION_TAKE_FAILED = 401


class PublisherTake:
    """Takes serialized messages of one subscription with the GID of their publisher.

    ``take() -> (cdr_bytes, publisher_gid_bytes, received_timestamp_ns, source_timestamp_ns) or
    None``; the GID is the 16 bytes of ``TopicEndpointInfo.endpoint_gid`` of that publisher.
    """

    def __init__(self, subscription, capacity=4096):
        self.rcl, rcutils = _rcl_libraries()
        self.subscription = subscription
        self.message = _SerializedMessage()
        allocator = rcutils.rcutils_get_default_allocator()
        if rcutils.rcutils_uint8_array_init(ctypes.byref(self.message), capacity, ctypes.byref(allocator)):
            raise MemoryError("rcutils_uint8_array_init failed")
        self.info = _MessageInfo()
        self._pointer = subscription.handle.pointer

    def take(self):
        with self.subscription.handle:
            ret = self.rcl.rcl_take_serialized_message(self._pointer, ctypes.byref(self.message),
                                                       ctypes.byref(self.info), None)
        if ret == _RCL_RET_SUBSCRIPTION_TAKE_FAILED:
            return None
        if ret != _RCL_RET_OK:
            raise RuntimeError(f"rcl_take_serialized_message returned {ret}")
        info = self.info
        return (ctypes.string_at(self.message.buffer, self.message.buffer_length),
                bytes(info.publisher_gid.data), info.received_timestamp, info.source_timestamp)


def endpoint_gid(info):
    """The 16-byte GID of a ``TopicEndpointInfo`` (what :class:`PublisherTake` returns)."""
    return bytes(info.endpoint_gid[:GID_SIZE])


class NeverExecuted(CallbackGroup):
    """Callback group whose entities the executor never waits on or runs (their messages are
    taken with :func:`take`, e.g. by a timer)."""

    def can_execute(self, entity):
        return False

    def beginning_execution(self, entity):
        return False

    def ending_execution(self, entity):
        pass


class SubscriptionWait:
    """Wait for one subscription's messages outside the executor (the loop nodes' hot path).

    The wait set is built once and holds only the subscription and the signal guard condition,
    so SIGINT/SIGTERM still wake it (and :func:`flutter_sim.ros.common.run_node` ends the
    node). Use it as a context manager, from a node's own loop or from inside a callback.

    Parameters
    ----------
    node : rclpy.node.Node
    subscription : rclpy.subscription.Subscription
        A subscription of `node`.
    """

    def __init__(self, node, subscription, with_publisher=False):
        self.subscription = subscription
        self.context = node.context
        self._signal_guard = SignalHandlerGuardCondition(node.context)
        self._handles = ExitStack()
        for handle in (subscription.handle, self._signal_guard.handle, node.context.handle):
            self._handles.enter_context(handle)
        self._wait_set = rclpy_implementation.WaitSet(1, 1, 0, 0, 0, 0, node.context.handle)
        self._take = subscription.handle.take_message
        self._msg_type = subscription.msg_type
        self._raw = subscription.raw
        self._publisher_take = PublisherTake(subscription) if with_publisher else None

    def take(self):
        """The next ``(message, info)`` of the subscription, or None if none is there.

        With ``with_publisher``, `info` is ``{"publisher_gid": bytes, "received_timestamp": ns,
        "source_timestamp": ns}``."""
        if self._publisher_take is None:
            return self._take(self._msg_type, self._raw)
        taken = self._publisher_take.take()
        if taken is None:
            return None
        data, gid, received_ns, sent_ns = taken
        message = data if self._raw else deserialize_message(data, self._msg_type)
        return message, {"publisher_gid": gid, "received_timestamp": received_ns, "source_timestamp": sent_ns}

    def take_raw(self):
        """With ``with_publisher``: the next ``(cdr_bytes, publisher_gid, received_ns, source_ns)``
        (:meth:`PublisherTake.take`, no deserialization), or None if none is there."""
        return self._publisher_take.take()

    def wait(self, timeout_ns):
        """Block until a message is ready, a signal arrives or `timeout_ns` [ns] pass.

        Returns
        -------
        bool
            Whether a message is ready.

        Raises
        ------
        rclpy.executors.ExternalShutdownException
            If the context was shut down meanwhile (as the executor's spin does).
        """
        wait_set = self._wait_set
        wait_set.clear_entities()
        wait_set.add_subscription(self.subscription.handle)
        wait_set.add_guard_condition(self._signal_guard.handle)
        wait_set.wait(max(int(timeout_ns), 0))
        if not self.context.ok():
            raise ExternalShutdownException()
        return bool(wait_set.get_ready_entities("subscription"))

    def close(self):
        self._handles.close()
        self._signal_guard.destroy()

    def __enter__(self):
        return self

    def __exit__(self, *exc_info):
        self.close()
