"""The live ROS graph for the Foxglove app, without foxglove_bridge (not on PyPI).

A WebSocket server of the ``foxglove-sdk`` package (subprotocol
``foxglove.sdk.v1``) and one rclpy node, ``capsule_foxglove_bridge``:

* the graph is polled every ``discovery_period`` s; every topic with a
  publisher (hidden ones, a name part starting with ``_``, only when listed;
  only the listed ones when ``topics`` is given) is advertised as a channel with
  message encoding ``cdr`` and its full ``ros2msg`` definition, every dependency
  included, exactly as the recorder writes it into an MCAP file
  (:func:`capsule_ros.bag.schema.message_definition`); a topic whose last
  publisher went away is unadvertised;
* a topic is subscribed on ROS only while a client subscribes to its channel,
  raw (the CDR bytes are forwarded unchanged), keep last ``queue_depth``, QoS
  matched to the publishers' offers (:func:`capsule_ros.bag.qos.qos_for_offers`).
  Log time = the DDS receive time.  The last messages of a transient-local topic
  are sent again when another client subscribes (they are latched: a late
  client must see them too);
* messages are taken by one loop, every ``poll_period`` s, everything queued per
  topic at once, with no executor (nothing wakes up per message; the
  recorder's poll design).  The bridge publishes nothing a simulator waits for
  (no ``capsule_recorder/progress``): it can drop messages, never slow anyone.

:func:`serve` is the whole lifetime: checks, server, rclpy, loop, clean exit.
"""
from __future__ import annotations

import ipaddress
import os
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Sequence

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

from capsule_ros.bag.schema import MessageDefinitionError, message_definition

from . import DEFAULT_HOST, DEFAULT_PORT, NODE_NAME
from ..bag.qos import qos_for_offers
from ..dds import fastdds_profile
from ..nodes._subscriptions import message_class, take_all

__all__ = ['DEFAULT_HOST', 'DEFAULT_PORT', 'NODE_NAME', 'MESSAGE_ENCODING', 'BridgeError',
           'FoxgloveBridge', 'check_host', 'check_port', 'check_topics', 'start_server', 'serve']

MESSAGE_ENCODING = 'cdr'
#: messages of a transient-local topic kept to be sent again to a client that subscribes later
LATCHED_CACHE = 32
#: seconds after a client's subscription at which the latched messages are sent again
LATCHED_RESEND_DELAY = 0.05


class BridgeError(ValueError):
    """A refused configuration (host, port, topic name); the message is one line for the user."""


# --------------------------------------------------------------------------- checks
def check_port(value: Any) -> int:
    """A TCP port 0..65535 (0 = any free port)."""
    try:
        port = int(str(value).strip())
    except ValueError:
        raise BridgeError(f'--port: not an integer: {value!r}') from None
    if not 0 <= port <= 65535:
        raise BridgeError(f'--port: must be in 0..65535 (0 = any free port), got {port}')
    return port


def check_host(host: str | None, explicit: bool = False) -> tuple[str, bool]:
    """(address to bind, reachable from the network) for ``host`` (None = 127.0.0.1).

    Only numeric addresses and ``localhost`` are taken (a host name is not looked
    up).  A non-loopback address is refused unless ``explicit`` (the user typed it).
    """
    text = DEFAULT_HOST if host is None else str(host).strip()
    if text.lower() == 'localhost':
        return DEFAULT_HOST, False
    bare = text[1:-1] if text.startswith('[') and text.endswith(']') else text
    try:
        address = ipaddress.ip_address(bare)
    except ValueError:
        raise BridgeError(f'--host: {text!r} is not an IP address (give a numeric one, e.g. '
                          f'127.0.0.1 or ::1; host names are not resolved)') from None
    if address.is_loopback:
        return str(address), False
    if not explicit:
        raise BridgeError(f'host {address} is not a loopback address: the ROS graph would be '
                          f'reachable from the network; pass --host {address} explicitly')
    return str(address), True


def check_topics(names: Iterable[str] | None) -> list[str]:
    """Fully qualified topic names; items may be comma-separated lists; relative names from /.

    Each name must be a valid ROS topic name also once expanded (``~`` is the
    bridge node's namespace), so ``a//b`` is refused as rcl would.
    """
    from rclpy.exceptions import InvalidTopicNameException
    from rclpy.expand_topic_name import expand_topic_name
    from rclpy.validate_full_topic_name import validate_full_topic_name
    from rclpy.validate_topic_name import validate_topic_name

    out: list[str] = []
    for item in names or ():
        for name in str(item).split(','):
            name = name.strip()
            if not name:
                continue
            try:
                validate_topic_name(name)
                full = expand_topic_name(name, NODE_NAME, '/')
                validate_full_topic_name(full)
            except (InvalidTopicNameException, ValueError) as exc:
                why = str(exc).splitlines()[0].rstrip(': ')
                why = why.split(', at /')[0].replace('Invalid topic name: ', '')
                raise BridgeError(f'--topics: invalid topic name {name!r} ({why})') from None
            out.append(full)
    return out


def url_of(address: str, port: int) -> str:
    """``ws://address:port`` (IPv6 in brackets)."""
    host = f'[{address}]' if ':' in address else address
    return f'ws://{host}:{port}'


# --------------------------------------------------------------------------- server
class _SinkEvents:
    """The server's listener: notes subscription changes; the bridge loop acts on them.

    Called on the SDK's threads, so it only records (thread-safe deque, event).
    """

    def __init__(self) -> None:
        self.subscribed: deque[int] = deque()   # channel ids a client subscribed to
        self.changed = threading.Event()

    def on_subscribe(self, client: Any, channel: Any) -> None:
        self.subscribed.append(channel.id)
        self.changed.set()

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        self.changed.set()


def start_server(address: str, port: int, context: Any, listener: Any = None) -> Any:
    """A foxglove WebSocket server bound to ``address:port`` (BridgeError when it cannot bind)."""
    import foxglove

    try:
        return foxglove.start_server(name=NODE_NAME, host=address, port=port, context=context,
                                     server_listener=listener)
    except (RuntimeError, OverflowError, ValueError) as exc:
        why = str(exc).replace('FoxgloveError: ', '').splitlines()[0] if str(exc) else repr(exc)
        if 'in use' in why.lower():
            raise BridgeError(f'port {port} on {address} is in use (another server, e.g. a '
                              f'running capsule-ros foxglove?); choose one with --port') from None
        raise BridgeError(f'cannot serve on {url_of(address, port)}: {why}') from None


# --------------------------------------------------------------------------- the node
def _is_hidden(name: str) -> bool:
    return any(part.startswith('_') for part in name.split('/') if part)


def _never_called(msg: Any) -> None:  # pragma: no cover - the loop takes the messages itself
    pass


@dataclass
class _Topic:
    """One advertised topic: its channel and, while a client watches, its ROS subscription."""
    name: str
    type: str
    msg_type: Any
    channel: Any                      # foxglove.Channel
    subscription: Any = None
    deliver: Callable[[bytes, dict], None] | None = None
    latched: bool = False
    cache: deque | None = None        # (data, log time) of a latched topic


class FoxgloveBridge(Node):
    """Advertises the graph's topics on a foxglove ``Context`` and forwards their raw messages.

    Not spun by an executor: :meth:`spin` (or :meth:`step`) does everything on
    the calling thread.  ``events`` is the server's listener (:class:`_SinkEvents`);
    without it subscriptions follow the clients at every discovery only.
    """

    def __init__(self, context: Any, events: _SinkEvents | None = None, *,
                 topics: Sequence[str] = (), include_hidden: bool = False,
                 queue_depth: int = 1000, poll_period: float = 0.002,
                 discovery_period: float = 0.5, drain: int = 1000) -> None:
        super().__init__(NODE_NAME, start_parameter_services=False)
        self._fx = context
        self._events = events or _SinkEvents()
        self._topic_list = {self._resolve(t) for t in topics}
        self._include_hidden = include_hidden
        self._queue_depth = int(queue_depth)
        self._poll_period = float(poll_period)
        self._discovery_period = float(discovery_period)
        self._drain = int(drain)
        self._topics: dict[str, _Topic] = {}
        self._failed: dict[tuple[str, str], str] = {}   # (topic, type) -> why not bridged
        self._watched: tuple[_Topic, ...] = ()
        self._resend: dict[int, float] = {}   # channel id -> when to resend its latched messages
        self._stop = threading.Event()
        self._next_discovery = 0.0
        self.forwarded = 0

    # -- selection ---------------------------------------------------------------------
    def _resolve(self, topic: str) -> str:
        try:
            return self.resolve_topic_name(topic)
        except Exception:
            return topic if topic.startswith('/') else '/' + topic

    def _selected(self, name: str) -> bool:
        if self._topic_list:
            return name in self._topic_list
        return self._include_hidden or not _is_hidden(name)

    @property
    def advertised(self) -> dict[str, str]:
        """topic -> type of every advertised channel."""
        return {name: t.type for name, t in self._topics.items()}

    # -- the loop ----------------------------------------------------------------------
    def spin(self) -> None:
        """Discover, follow the clients' subscriptions and forward messages until stopped."""
        while not self._stop.is_set() and self.context.ok():
            try:
                timeout = self.step()
            except Exception as exc:  # the context shut down (signal), or a broken topic
                if self._stop.is_set() or not self.context.ok():
                    break
                self.get_logger().error(f'bridge loop: {exc}')
                timeout = self._discovery_period
            if timeout > 0:
                self._events.changed.wait(timeout)

    def step(self) -> float:
        """One round (discovery when due, subscriptions, forwarding); returns the seconds to wait."""
        now = time.monotonic()
        if now >= self._next_discovery:
            self._discover()
            self._follow_clients(now)
            self._next_discovery = now + self._discovery_period
        elif self._events.changed.is_set():
            self._events.changed.clear()
            self._follow_clients(now)
        if self._resend:
            self._resend_latched(now)
        if self._watched:
            self.forwarded += self._poll()
            return self._poll_period
        wake = min([self._next_discovery, *self._resend.values()])
        return max(wake - time.monotonic(), 0.0)

    def stop(self) -> None:
        """Make :meth:`spin` return (from any thread)."""
        self._stop.set()
        self._events.changed.set()

    def _poll(self) -> int:
        limit = self._drain
        return sum(take_all(t.subscription, t.msg_type, limit, t.deliver) for t in self._watched)

    # -- graph -------------------------------------------------------------------------
    def _discover(self) -> None:
        graph = self.get_topic_names_and_types()
        present = dict(graph)
        for name, topic in list(self._topics.items()):
            types = present.get(name)
            if not types or topic.type not in types or self.count_publishers(name) == 0:
                self._unadvertise(name, 'no publisher left')
        for name, types in graph:
            if name in self._topics or not self._selected(name):
                continue
            if all((name, t) in self._failed for t in types):
                continue
            infos = self.get_publishers_info_by_topic(name)
            if not infos:
                continue  # only subscribers so far: nothing to show
            type_name = infos[0].topic_type
            if (name, type_name) not in self._failed:
                self._advertise(name, type_name, types)

    def _advertise(self, name: str, type_name: str, types: list[str]) -> None:
        import foxglove

        if len(types) > 1:
            self.get_logger().warning(f'topic {name} has several types {types}; bridging '
                                      f'{type_name}')
        try:
            msg_type = message_class(type_name)
            encoding, text = message_definition(type_name)
        except (ImportError, ValueError, MessageDefinitionError) as exc:
            self._failed[(name, type_name)] = str(exc)
            self.get_logger().warning(f'topic {name} [{type_name}] is not bridged: {exc}')
            return
        schema = foxglove.Schema(name=type_name, encoding=encoding, data=text.encode('utf-8'))
        channel = foxglove.Channel(name, schema=schema, message_encoding=MESSAGE_ENCODING,
                                   context=self._fx)
        self._topics[name] = _Topic(name, type_name, msg_type, channel)
        self.get_logger().info(f'advertised {name} [{type_name}]')

    def _unadvertise(self, name: str, why: str) -> None:
        topic = self._topics.pop(name)
        if topic.subscription is not None:
            self._unsubscribe(topic)
            self._update_watched()
        topic.channel.close()
        self._info(f'unadvertised {name} ({why})')

    # -- clients -----------------------------------------------------------------------
    def _follow_clients(self, now: float) -> None:
        """ROS subscriptions for exactly the channels a client subscribes to."""
        subscribed = self._events.subscribed
        while subscribed:   # a client subscribed: a latched topic's messages go out again
            self._resend.setdefault(subscribed.popleft(), now + LATCHED_RESEND_DELAY)
        changed = False
        for topic in list(self._topics.values()):
            wanted = topic.channel.has_sinks()
            if wanted and topic.subscription is None:
                if self._subscribe(topic):
                    changed = True
                    self._resend.pop(topic.channel.id(), None)   # DDS delivers the history
            elif not wanted and topic.subscription is not None:
                self._unsubscribe(topic)
                changed = True
        if changed:
            self._update_watched()

    def _resend_latched(self, now: float) -> None:
        """The cached messages of latched topics that a client subscribed to (when due).

        Not at once: the SDK calls ``on_subscribe`` before the new client's sink is
        registered, a message logged right then would miss it (foxglove-sdk PR #533).
        The clients already subscribed get the messages twice (harmless for latched
        state such as markers).
        """
        by_id = {t.channel.id(): t for t in self._watched if t.cache}
        for channel_id, due in list(self._resend.items()):
            if due > now:
                continue
            del self._resend[channel_id]
            topic = by_id.get(channel_id)
            if topic is None:
                continue  # not latched, or its subscription is new: DDS delivers the history
            log = topic.channel.base.log
            for data, log_time in tuple(topic.cache):
                log(data, log_time)

    def _subscribe(self, topic: _Topic) -> bool:
        infos = [i for i in self.get_publishers_info_by_topic(topic.name)
                 if i.topic_type == topic.type]
        if not infos:
            return False  # gone meanwhile; the next discovery unadvertises it
        qos = qos_for_offers(infos, 'subscription', depth=self._queue_depth)
        topic.latched = qos.durability == DurabilityPolicy.TRANSIENT_LOCAL
        topic.cache = deque(maxlen=LATCHED_CACHE) if topic.latched else None
        topic.deliver = self._make_deliver(topic)
        topic.subscription = self.create_subscription(topic.msg_type, topic.name, _never_called,
                                                      qos, raw=True)
        reliable = qos.reliability == ReliabilityPolicy.RELIABLE
        self.get_logger().info(f'subscribed {topic.name} ({"reliable" if reliable else "best effort"}'
                               f'{", transient local" if topic.latched else ""})')
        return True

    def _unsubscribe(self, topic: _Topic) -> None:
        subscription, topic.subscription = topic.subscription, None
        topic.cache = None
        try:
            self.destroy_subscription(subscription)
        except Exception:  # shutting down
            pass
        self._info(f'unsubscribed {topic.name} (no client watches it)')

    def _info(self, text: str) -> None:
        if self.context.ok():  # after a signal rclpy has shut the context: no more /rosout
            self.get_logger().info(text)

    def _update_watched(self) -> None:
        self._watched = tuple(t for t in self._topics.values() if t.subscription is not None)

    @staticmethod
    def _make_deliver(topic: _Topic) -> Callable[[bytes, dict], None]:
        log = topic.channel.base.log
        cache = topic.cache
        if cache is None:
            def deliver(data: bytes, info: dict) -> None:
                log(data, info['received_timestamp'])
        else:
            def deliver(data: bytes, info: dict) -> None:
                stamp = info['received_timestamp']
                cache.append((data, stamp))
                log(data, stamp)
        return deliver

    def close(self) -> None:
        """Unadvertise every channel and drop the subscriptions."""
        self.stop()
        for name in list(self._topics):
            try:
                self._unadvertise(name, 'shutting down')
            except Exception:
                self._topics.pop(name, None)


# --------------------------------------------------------------------------- lifetime
def serve(host: str | None = None, port: Any = DEFAULT_PORT, topics: Iterable[str] = (), *,
          explicit_host: bool = False, announce: Callable[[str], None] | None = None,
          **options: Any) -> int:
    """Serve the live graph until Ctrl-C/SIGTERM; returns the exit code (0).

    Raises :class:`BridgeError` before anything starts when the host, port or a
    topic name is refused or the port cannot be bound.  ``options`` go to
    :class:`FoxgloveBridge` (queue_depth, poll_period, discovery_period, ...).
    """
    from capsule_ros.nodes._common import prepare_environment

    port = check_port(port)
    address, network = check_host(host, explicit_host)
    names = check_topics(topics)
    prepare_environment()
    say = announce or (lambda line: print(line, flush=True))

    import foxglove

    fx_context = foxglove.Context()
    events = _SinkEvents()
    server = start_server(address, port, fx_context, events)
    bridge = None
    try:
        import rclpy

        rclpy.init(args=[])
        try:
            with fastdds_profile():
                bridge = FoxgloveBridge(fx_context, events, topics=names, **options)
            if network:
                print(f'capsule-ros foxglove: warning: listening on {address}: the ROS graph is '
                      f'reachable from the network (no authentication)', file=sys.stderr,
                      flush=True)
            say(f'capsule-ros foxglove: serving the ROS graph (ROS_DOMAIN_ID '
                f'{os.environ.get("ROS_DOMAIN_ID") or 0}) on {url_of(address, server.port)}; in the '
                f'Foxglove app: Open connection > Foxglove WebSocket; Ctrl-C stops')
            bridge.spin()
        except KeyboardInterrupt:
            pass
        finally:
            if bridge is not None:
                forwarded, count = bridge.forwarded, len(bridge.advertised)
                bridge.close()
                bridge.destroy_node()
                print(f'[{NODE_NAME}] forwarded {forwarded} messages; {count} topics were '
                      f'advertised at the end', file=sys.stderr, flush=True)
            if rclpy.ok():
                rclpy.shutdown()
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()
    return 0
