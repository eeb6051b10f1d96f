"""``IiwaCommandPublisher``: the hardware station's ``lcmt_iiwa_command`` publisher, which sends
nothing until it is enabled (so no command goes out before the arm's measured position is known)."""

from __future__ import annotations

import math
import time
from typing import Callable

import numpy as np
from pydrake.systems.framework import EventStatus, LeafSystem

IIWA_NUM_JOINTS = 7


class IiwaCommandPublisher(LeafSystem):
    """Publishes ``lcmt_iiwa_command`` (position and torque mode) every ``period_s``.

    .. pydrake_system::

        name: IiwaCommandPublisher
        input_ports:
        - position
        - torque
        - enabled
        output_ports: []

    ``position`` (7, rad) and ``torque`` (7, N m; unconnected: zero) are sent as
    ``joint_position`` and ``joint_torque``, ``utime`` the context time in microseconds.
    ``enabled`` (1; unconnected: enabled): no message is sent while it is <= 0.5.
    ``lcm``: a DrakeLcmInterface (not an LcmInterfaceSystem). ``published`` counts the messages.
    ``max_catch_up_s``: the most the messages' context time ran ahead of ``clock`` (wall seconds)
    over any stretch of them, max over i < j of (t_j - t_i) - (wall_j - wall_i); 0 when they never
    went out faster than real time. A simulator catching up after a stall shows here: the arm
    received that much motion at once.
    """

    def __init__(self, lcm, channel: str, period_s: float, *, clock: Callable[[], float] = time.monotonic):
        super().__init__()
        self._clock = clock
        self._slack_max = -math.inf  # the largest wall minus context time so far
        self.max_catch_up_s = 0.0
        self._lcm = lcm
        self._channel = str(channel)
        self._position = self.DeclareVectorInputPort("position", IIWA_NUM_JOINTS)
        self._torque = self.DeclareVectorInputPort("torque", IIWA_NUM_JOINTS)
        self._enabled = self.DeclareVectorInputPort("enabled", 1)
        self.DeclarePeriodicPublishEvent(float(period_s), 0.0, self._publish)
        self.published = 0

    def _publish(self, context):
        from drake import lcmt_iiwa_command

        if self._enabled.HasValue(context) and float(self._enabled.Eval(context)[0]) <= 0.5:
            return EventStatus.DidNothing()
        q = np.asarray(self._position.Eval(context), float)
        tau = np.asarray(self._torque.Eval(context), float) if self._torque.HasValue(context) \
            else np.zeros(IIWA_NUM_JOINTS)
        msg = lcmt_iiwa_command()
        msg.utime = int(round(context.get_time() * 1e6))
        msg.num_joints = IIWA_NUM_JOINTS
        msg.joint_position = [float(v) for v in q]
        msg.num_torques = IIWA_NUM_JOINTS
        msg.joint_torque = [float(v) for v in tau]
        self._lcm.Publish(channel=self._channel, buffer=msg.encode())
        self.published += 1
        slack = self._clock() - context.get_time()
        self._slack_max = max(self._slack_max, slack)
        self.max_catch_up_s = max(self.max_catch_up_s, self._slack_max - slack)
        return EventStatus.Succeeded()


__all__ = ["IIWA_NUM_JOINTS", "IiwaCommandPublisher"]
