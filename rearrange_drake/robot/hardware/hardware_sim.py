"""The hardware simulator: the simulated station as a stand-in robot on LCM.

It subscribes ``lcmt_iiwa_command`` on ``IIWA_COMMAND`` (:class:`CommandPlayout`: the arm holds
its measured position until the first command, then follows each command at the time it was
sent, also when this process is starved of CPU), publishes ``lcmt_iiwa_status`` on
``IIWA_STATUS`` every 5 ms and each camera's colour image as ``lcmt_image_array`` (zlib) on
``DRAKE_RGBD_CAMERA_IMAGES_<name>`` at the camera's fps, as a real iiwa driver and camera driver
would, so that ``rearrange run --hardware`` closes the loop against it
(``rearrange hardware-sim SCENARIO --lcm-url URL``). :class:`Fault` s drop or delay messages.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from pydrake.systems.framework import EventStatus, LeafSystem

from ..station import IIWA_COMMAND_CHANNEL, IIWA_LCM_PERIOD_S, IIWA_OUTPUTS, IIWA_STATUS_CHANNEL

FAULT_KINDS = ("drop", "delay")
FAULT_TARGETS = ("status", "images")


@dataclass(frozen=True)
class Fault:
    """Messages of ``target`` (``status``: IIWA_STATUS, ``images``: every camera's) sent in
    [``start_s``, ``start_s + duration_s``) simulated seconds after the first ``IIWA_COMMAND``
    arrived are dropped (``kind`` drop) or sent ``delay_s`` later (``kind`` delay)."""

    kind: str
    target: str
    start_s: float
    duration_s: float
    delay_s: float = 0.0

    def covers(self, t: float) -> bool:
        return self.start_s <= t < self.start_s + self.duration_s


def parse_fault(kind: str, target: str, text: str) -> Fault:
    """A Fault from ``START:DURATION`` (drop) or ``START:DURATION:DELAY`` (delay), seconds;
    ValueError naming the expected form otherwise."""
    parts = str(text).split(":")
    want = 2 if kind == "drop" else 3
    try:
        values = [float(p) for p in parts]
    except ValueError:
        values = []
    if len(values) != want or not all(math.isfinite(v) and v >= 0 for v in values):
        form = "START:DURATION" if kind == "drop" else "START:DURATION:DELAY"
        raise ValueError(f"must be {form} (seconds >= 0), got {text!r}")
    return Fault(kind, target, values[0], values[1], values[2] if kind == "delay" else 0.0)


class FaultClock:
    """When the first ``IIWA_COMMAND`` arrived (simulated seconds; None before): the origin of the
    faults' times."""

    def __init__(self):
        self.origin_s = None


class _CommandWatch(LeafSystem):
    """Sets ``clock.origin_s`` when the CommandPlayout's ``time`` output first changes."""

    def __init__(self, clock: FaultClock):
        super().__init__()
        self._clock = clock
        self._time = self.DeclareVectorInputPort("command_time", 1)
        self._first = None
        self.DeclarePeriodicPublishEvent(IIWA_LCM_PERIOD_S, 0.0, self._watch)

    def _watch(self, context):
        if self._clock.origin_s is None:
            v = float(self._time.Eval(context)[0])
            if self._first is None:
                self._first = v
            elif v != self._first:
                self._clock.origin_s = context.get_time()
        return EventStatus.Succeeded()


class _FaultyLink:
    """Sends encoded messages on an LCM channel through the faults of one target."""

    def __init__(self, lcm, faults, target: str, clock: FaultClock | None = None):
        self._clock = clock
        self._lcm = lcm
        self._faults = [f for f in faults if f.target == target]
        self._late = []  # (due time, channel, bytes)
        self.sent = 0
        self.dropped = 0

    def send(self, t: float, channel: str, data: bytes) -> None:
        if self._late:
            due = [m for m in self._late if m[0] <= t]
            self._late = [m for m in self._late if m[0] > t]
            for _, ch, d in due:
                self._lcm.Publish(channel=ch, buffer=d)
                self.sent += 1
        origin = self._clock.origin_s if self._clock is not None else 0.0
        for f in self._faults if origin is not None else ():
            if f.covers(t - origin):
                if f.kind == "drop":
                    self.dropped += 1
                    return
                self._late.append((t + f.delay_s, channel, data))
                return
        self._lcm.Publish(channel=channel, buffer=data)
        self.sent += 1


@dataclass(frozen=True)
class _Playout:
    q: tuple = ()
    tau: tuple = (0.0,) * 7
    utime_s: float = 0.0
    offset_s: float | None = None
    queue: tuple = ()  # (utime s, q, tau), oldest first

    def __copy__(self):
        return self

    def __deepcopy__(self, memo):
        return self  # immutable


class CommandPlayout(LeafSystem):
    """The stand-in arm's command input: every ``lcmt_iiwa_command`` on ``channel`` of ``lcm``
    (a DrakeLcm, polled by the diagram's LcmInterfaceSystem), each applied at the simulated time
    its ``utime`` says it was sent, plus a latency, rather than the latest one whenever this
    process gets to read them.

    A real arm never stalls: it receives each command as it is sent. This simulator's process can
    be starved of CPU; it then catches up with real time, and a receiver that takes the latest
    message (Drake's IiwaCommandReceiver) hands the simulated arm the motion of the stall at once,
    a jump the real arm would not see. Here the commands queue and play out at their own pace;
    the latency is set by the first command and raised when one arrives already due (the sender
    stalled). A Drake LCM subscription keeps only the latest message, so a starved reader also
    loses commands: those missing between two received (a gap in ``utime``) are filled in,
    linearly between the two. When the queue runs more than ``max_latency_s`` ahead (this
    simulator slower than the sender) the oldest become due sooner, at most two an update: the
    arm then follows at up to twice the commands' pace rather than with a jump; only a backlog
    over ``max_backlog_s`` is cut, its oldest commands at once. A ``utime`` more than 0.5 s
    before the newest is a new sender and restarts the playout; other late or repeated commands
    are dropped.

    Input ``position_measured`` (7, rad: held until the first command, as the receiver does);
    outputs ``position`` (7, rad), ``torque`` (7, N m) and ``time`` (1, s: the applied command's
    ``utime``; 0 before the first). Updated every ``period_s``.
    """

    def __init__(self, lcm, channel: str, *, period_s: float = IIWA_LCM_PERIOD_S, max_latency_s: float = 0.1,
                 max_backlog_s: float = 1.0):
        super().__init__()
        self.period_s = float(period_s)
        self.max_latency_s = float(max_latency_s)
        self.max_backlog_s = float(max_backlog_s)
        self._inbox = []
        lcm.Subscribe(channel=channel, handler=self._inbox.append)
        self._measured = self.DeclareVectorInputPort("position_measured", 7)
        from pydrake.common.value import AbstractValue

        self._state = self.DeclareAbstractState(AbstractValue.Make(_Playout()))
        ticket = {self.abstract_state_ticket(self._state)}
        self.DeclareVectorOutputPort("position", 7, lambda c, o: o.SetFromVector(self._get(c).q or np.zeros(7)),
                                     ticket)
        self.DeclareVectorOutputPort("torque", 7, lambda c, o: o.SetFromVector(self._get(c).tau), ticket)
        self.DeclareVectorOutputPort("time", 1, lambda c, o: o.SetFromVector([self._get(c).utime_s]), ticket)
        self.DeclareInitializationUnrestrictedUpdateEvent(self._latch)
        self.DeclarePeriodicUnrestrictedUpdateEvent(float(period_s), 0.0, self._update)

    def _get(self, context) -> _Playout:
        return context.get_abstract_state(self._state).get_value()

    def _latch(self, context, state):
        q = tuple(float(v) for v in self._measured.Eval(context))
        state.get_mutable_abstract_state(self._state).set_value(_Playout(q=q))
        return EventStatus.Succeeded()

    def _update(self, context, state):
        from drake import lcmt_iiwa_command

        s = self._get(context)
        t = context.get_time()
        inbox = self._inbox[:]
        del self._inbox[:]
        queue, offset = list(s.queue), s.offset_s
        for data in inbox:
            m = lcmt_iiwa_command.decode(data)
            u = m.utime * 1e-6
            newest = queue[-1][0] if queue else (s.utime_s if offset is not None else -math.inf)
            if u <= newest:
                if u > newest - 0.5:
                    continue  # late or repeated
                queue, offset = [], None  # a new sender
            tau = tuple(float(v) for v in m.joint_torque) if m.num_torques == 7 else (0.0,) * 7
            q = tuple(float(v) for v in m.joint_position)
            last = queue[-1] if queue else ((s.utime_s, s.q, s.tau) if offset is not None else None)
            if last is not None and u - last[0] > 1.5 * self.period_s:
                # commands lost in between (a subscription keeps only the latest message): the
                # motion between the last one and this one, linearly, one command a period
                n = int(round((u - last[0]) / self.period_s))
                for k in range(1, n):
                    a = k / n
                    queue.append((last[0] + a * (u - last[0]), tuple(np.add(np.multiply(1 - a, last[1]),
                                                                            np.multiply(a, q))),
                                  tuple(np.add(np.multiply(1 - a, last[2]), np.multiply(a, tau)))))
            if offset is None or u + offset < t:
                offset = t - u  # the first command, or one already due: due now
            queue.append((u, q, tau))
        if queue and queue[-1][0] + offset - t > self.max_latency_s:
            offset = t + self.max_latency_s - queue[-1][0]  # the oldest become due sooner
        new = replace(s, offset_s=offset)
        played = 0
        while queue and (queue[0][0] + offset <= t + 1e-9 and played < 2
                         or queue[-1][0] - queue[0][0] > self.max_backlog_s):
            u, q, tau = queue.pop(0)
            new = replace(new, q=q, tau=tau, utime_s=u)
            played += 1
        state.get_mutable_abstract_state(self._state).set_value(replace(new, queue=tuple(queue)))
        return EventStatus.Succeeded()


class IiwaStatusPublisher(LeafSystem):
    """Publishes ``lcmt_iiwa_status`` from the station's ``iiwa.*`` outputs every ``period_s``
    (inputs named like them, 7 each; ``utime``: the context time in microseconds)."""

    def __init__(self, lcm, *, period_s: float = IIWA_LCM_PERIOD_S, faults=(), clock: FaultClock | None = None):
        super().__init__()
        self._ports = {name: self.DeclareVectorInputPort(name, 7) for name in IIWA_OUTPUTS}
        self.link = _FaultyLink(lcm, faults, "status", clock)
        self.DeclarePeriodicPublishEvent(float(period_s), 0.0, self._publish)

    def _publish(self, context):
        from drake import lcmt_iiwa_status

        v = {name: [float(x) for x in port.Eval(context)] for name, port in self._ports.items()}
        msg = lcmt_iiwa_status()
        msg.utime = int(round(context.get_time() * 1e6))
        msg.num_joints = 7
        msg.joint_position_measured = v["position_measured"]
        msg.joint_position_commanded = v["position_commanded"]
        msg.joint_position_ipo = [0.0] * 7
        msg.joint_velocity_estimated = v["velocity_estimated"]
        msg.joint_torque_measured = v["torque_measured"]
        msg.joint_torque_commanded = v["torque_commanded"]
        msg.joint_torque_external = v["torque_external"]
        self.link.send(context.get_time(), IIWA_STATUS_CHANNEL, msg.encode())
        return EventStatus.Succeeded()


def encode_image_array(rgba: np.ndarray, frame_name: str, utime: int) -> bytes:
    """An ``lcmt_image_array`` holding one RGB image, zlib-compressed (level 1: a few ms for
    640 x 480, a tenth of PNG's time), encoded."""
    import zlib

    from drake import lcmt_image, lcmt_image_array

    rgb = np.ascontiguousarray(np.asarray(rgba)[:, :, :3])
    img = lcmt_image()
    img.header.utime = utime
    img.header.frame_name = frame_name
    img.width, img.height = int(rgb.shape[1]), int(rgb.shape[0])
    img.row_stride = 3 * img.width
    img.pixel_format = lcmt_image.PIXEL_FORMAT_RGB
    img.channel_type = lcmt_image.CHANNEL_TYPE_UINT8
    img.bigendian = False
    img.compression_method = lcmt_image.COMPRESSION_METHOD_ZLIB
    img.data = zlib.compress(rgb.tobytes(), 1)
    img.size = len(img.data)
    msg = lcmt_image_array()
    msg.header.utime = utime
    msg.header.frame_name = frame_name
    msg.num_images = 1
    msg.images = [img]
    return msg.encode()


class ImagePublisher(LeafSystem):
    """Publishes the ``rgb_image`` input (ImageRgba8U) as ``lcmt_image_array`` (one zlib RGB image,
    ``frame_name`` the camera's name) on ``channel`` every ``period_s``, as Drake's cameras do."""

    def __init__(self, lcm, *, channel: str, frame_name: str, period_s: float, faults=(),
                 clock: FaultClock | None = None):
        super().__init__()
        from pydrake.common.value import AbstractValue
        from pydrake.systems.sensors import ImageRgba8U

        self._channel = channel
        self._frame_name = frame_name
        self._image = self.DeclareAbstractInputPort("rgb_image", AbstractValue.Make(ImageRgba8U()))
        self.link = _FaultyLink(lcm, faults, "images", clock)
        self.DeclarePeriodicPublishEvent(float(period_s), 0.0, self._publish)

    def _publish(self, context):
        t = context.get_time()
        image = self._image.Eval(context)
        self.link.send(t, self._channel, encode_image_array(image.data, self._frame_name, int(round(t * 1e6))))
        return EventStatus.Succeeded()


def MakeHardwareSimulator(scenario, *, lcm, spec=None, faults=()):
    """The simulated station (``MakeRearrangementStation(scenario)``, block poses from ``spec``)
    wired to LCM as a robot: see the module docstring. ``lcm``: a DrakeLcm (e.g.
    ``DrakeLcm("udpm://239.255.76.67:7667?ttl=0")``). Subsystems: ``station``,
    ``iiwa_status_publisher``, ``<camera>.image_publisher``; output ``block_poses`` (ground truth)."""
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.lcm import LcmInterfaceSystem
    from pydrake.systems.primitives import SharedPointerSystem

    from ..scenario import camera_configs
    from ..station import MakeRearrangementStation
    from ..station_spec import ResolveStationSpec
    from .image_sources import DRAKE_CAMERA_CHANNEL_PREFIX

    spec = spec if spec is not None else ResolveStationSpec(scenario)
    builder = DiagramBuilder()
    station = builder.AddNamedSystem("station", MakeRearrangementStation(scenario, spec=spec))
    builder.AddNamedSystem("lcm_holder", SharedPointerSystem(lcm))
    builder.AddNamedSystem("lcm", LcmInterfaceSystem(lcm))  # polls lcm while simulating
    receiver = builder.AddNamedSystem("iiwa_command_playout", CommandPlayout(lcm, IIWA_COMMAND_CHANNEL))
    builder.Connect(station.GetOutputPort("iiwa.position_measured"), receiver.GetInputPort("position_measured"))
    builder.Connect(receiver.GetOutputPort("position"), station.GetInputPort("iiwa.position"))
    builder.Connect(receiver.GetOutputPort("torque"), station.GetInputPort("iiwa.feedforward_torque"))
    clock = FaultClock()
    watch = builder.AddNamedSystem("iiwa_command_watch", _CommandWatch(clock))
    builder.Connect(receiver.GetOutputPort("time"), watch.get_input_port())
    status = builder.AddNamedSystem("iiwa_status_publisher", IiwaStatusPublisher(lcm, faults=faults, clock=clock))
    for name in IIWA_OUTPUTS:
        builder.Connect(station.GetOutputPort(f"iiwa.{name}"), status.GetInputPort(name))
    for name, config in camera_configs(scenario).items():
        pub = builder.AddNamedSystem(f"{name}.image_publisher", ImagePublisher(
            lcm, channel=DRAKE_CAMERA_CHANNEL_PREFIX + name, frame_name=name, period_s=1.0 / float(config.fps),
            faults=faults, clock=clock))
        builder.Connect(station.GetOutputPort(f"{name}.rgb_image"), pub.GetInputPort("rgb_image"))
    builder.ExportOutput(station.GetOutputPort("block_poses"), "block_poses")
    diagram = builder.Build()
    diagram.set_name("hardware_simulator")
    return diagram


__all__ = ["CommandPlayout", "FAULT_KINDS", "FAULT_TARGETS", "Fault", "FaultClock", "IiwaStatusPublisher", "ImagePublisher",
           "MakeHardwareSimulator", "encode_image_array", "parse_fault"]
