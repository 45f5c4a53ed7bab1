"""Live view: the recorded topics served over the Foxglove WebSocket protocol as they arrive.

:class:`LiveView` runs a ``foxglove-sdk`` WebSocket server (protocol
``foxglove.websocket.v1``) on the loopback interface only and advertises one channel per
recorded topic of :mod:`flutter_sim.topics`, with the schema the bag stores for it: name
``pkg/msg/Type``, encoding ``ros2msg``, text :func:`flutter_sim.recording.message_definition`.
Messages are forwarded as the CDR bytes the recorder received, unchanged (message encoding
``cdr``), with the receive time as log time, so Foxglove or Lichtblick decode them like a bag.

The recorder node owns one (ROS parameter ``live_port``, set by ``flutter launch --live``) and
hands it every message it writes to the bag: the viewer sees exactly what is recorded (the
pinned controller's commands, the plant's events). A client that connects late sees the run
from then on; the server keeps no backlog.
"""
from flutter_sim.errors import InputError

#: Interface the server binds: the live view is for this machine only.
LIVE_HOST = "127.0.0.1"
#: Port of ``--live`` without a value (the Foxglove WebSocket default).
DEFAULT_LIVE_PORT = 8765


def live_url(port):
    """``ws://127.0.0.1:PORT``: the address a viewer opens."""
    return f"ws://{LIVE_HOST}:{port}"


def check_port_number(port):
    """Raise :class:`InputError` unless `port` is a TCP port number (int, 1..65535)."""
    if isinstance(port, bool) or not isinstance(port, int) or not 1 <= port <= 65535:
        raise InputError(f"live view: port {port!r} is not a TCP port (1..65535)")


def check_live_port(port):
    """Raise :class:`InputError` unless `port` is a TCP port number free on 127.0.0.1.

    The port is bound and let go at once: a port another process holds fails here, with one
    line, before any node starts. (Another process may still take it before the recorder does;
    the recorder then ends with the same kind of line.)
    """
    import socket

    check_port_number(port)
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        try:
            probe.bind((LIVE_HOST, port))
        except OSError as exc:
            raise InputError(f"live view: {LIVE_HOST}:{port} is in use ({exc.strerror or exc})") from None


class LiveView:
    """Foxglove WebSocket server of the recorded topics; see the module docstring.

    Parameters
    ----------
    port : int
        TCP port on 127.0.0.1 (1..65535).
    served_topics : sequence of flutter_sim.topics.Topic
        Topics to advertise (each with its ``type_name``).
    prefixes : list of str, optional
        Install prefixes for the .msg files (default: the ament prefixes).

    Raises
    ------
    InputError
        The port is not a port number or cannot be bound (in use).
    """

    def __init__(self, port, served_topics, prefixes=None):
        import foxglove

        from flutter_sim.recording import message_definition

        check_port_number(port)
        # An own context: the channels go to this server only, not to the SDK's global sinks.
        # It is kept: once the Python object is collected, the server advertises no channel.
        self._context = context = foxglove.Context()
        self._channels = {
            topic.name: foxglove.Channel(
                topic.name, message_encoding="cdr", context=context,
                schema=foxglove.Schema(name=topic.type_name, encoding="ros2msg",
                                       data=message_definition(topic.type_name, prefixes).encode("utf-8")))
            for topic in served_topics
        }
        try:
            self._server = foxglove.start_server(name="flutter", host=LIVE_HOST, port=port, context=context)
        except RuntimeError as exc:  # FoxgloveError: "Failed to bind port: Address already in use ..."
            raise InputError(f"live view: cannot serve on {LIVE_HOST}:{port}: {exc}") from None
        self.port = self._server.port

    def forward(self, topic_name, data, log_time_ns):
        """Send one message to every subscribed client.

        Parameters
        ----------
        topic_name : str
            One of the served topics.
        data : bytes
            The message's CDR serialization, as received.
        log_time_ns : int
            Receive time [ns since the epoch].
        """
        self._channels[topic_name].log(bytes(data), log_time=log_time_ns)

    def close(self):
        """Stop the server (clients see the connection close)."""
        self._server.stop()
