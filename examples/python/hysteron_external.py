"""The loop of an external hysteron controller, on iceoryx2's Python package.

A controller node of `kind = "external"` starts your program with HYSTERON_GROUP,
HYSTERON_INSTANCE, HYSTERON_RATE_HZ and HYSTERON_MODE set, sends it one ExternalObservation per
period and forwards its answer to the plant; deadlines, misses, NaN rejection, restarts and
live swaps are the node's business. Your law is an object with

    step(obs) -> (v, u_d, ym, sigma)   # v: the field (V/m); NaN for what the law lacks
    track(obs)                         # optional: obs.applied_v drove the plant (a swap's warm-up)

where obs has seq, t, r, y, ydot, u_measured, applied_v and period_s. `serve(law)` connects,
says HELLO, and answers until the node sends its last observation (or dies).
"""

import math
import os
import sys

import iceoryx2 as iox2

import hysteron_samples as hs

NAN = float("nan")
# How often an idle wait looks whether its node is still there, s.
_PARENT_CHECK_S = 0.2


def _open(node, group, suffix):
    return node.service_builder(iox2.ServiceName.new(hs.service_name(group, suffix)))


def serve(law):
    """Answer the node's observations with `law` until the run ends."""
    group = os.environ["HYSTERON_GROUP"]
    instance = int(os.environ["HYSTERON_INSTANCE"])
    parent = os.getppid()
    iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
    node = iox2.NodeBuilder.new().config(hs.ipc_config(iox2)).create(iox2.ServiceType.Ipc)
    observations = (
        _open(node, group, hs.ExternalObservation.SERVICE)
        .publish_subscribe(hs.ExternalObservation)
        .open()
        .subscriber_builder()
        .create()
    )
    answers = (
        _open(node, group, hs.ExternalAnswer.SERVICE)
        .publish_subscribe(hs.ExternalAnswer)
        .open()
        .publisher_builder()
        .create()
    )
    observed = _open(node, group, hs.Events.EXTERNAL_OBSERVATION).event().open().listener_builder().create()
    answered = _open(node, group, hs.Events.EXTERNAL_ANSWER).event().open().notifier_builder().create()

    def answer(seq, flags, v, u_d, ym, sigma):
        answers.send_copy(
            hs.ExternalAnswer.new(
                seq=seq, instance=instance, flags=flags, v=v, u_d=u_d, ym=ym, sigma=sigma
            )
        )
        answered.notify()

    answer(0, hs.AnswerFlags.HELLO, NAN, NAN, NAN, NAN)
    track = getattr(law, "track", None)
    while True:
        sample = observations.receive()
        if sample is None:
            observed.timed_wait(iox2.Duration.from_secs_f64(_PARENT_CHECK_S))
            if os.getppid() != parent:
                return  # the node is gone: nobody reads the answers
            continue
        obs = sample.payload().contents
        if not obs.layout_ok():
            sys.exit("hysteron_external: an observation with a foreign layout: regenerate hysteron_samples.py")
        if obs.instance != instance:
            continue
        if obs.flags & hs.ObservationFlags.LAST:
            return
        if obs.flags & hs.ObservationFlags.TRACK:
            if track is not None:
                track(obs)
            continue
        v, u_d, ym, sigma = law.step(obs)
        answer(obs.seq, 0, float(v), float(u_d), float(ym), float(sigma))


def finite_or(x, default):
    """`x` when it is a finite number, else `default` (u_measured is NaN when not measured)."""
    return x if math.isfinite(x) else default
