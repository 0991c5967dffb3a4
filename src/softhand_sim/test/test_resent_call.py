"""common.ResentCall over DDS: an unanswered call is sent again, an answered one is not."""

import time

import pytest
import rclpy
from std_srvs.srv import Trigger

from softhand_sim.ros.common import ResentCall

pytestmark = [pytest.mark.ros]


@pytest.fixture
def graph():
    context = rclpy.context.Context()
    rclpy.init(context=context)
    server = rclpy.create_node('resent_server', context=context)
    client = rclpy.create_node('resent_client', context=context)
    calls = []

    def answer(request, response):
        calls.append(time.monotonic())
        response.success = True
        return response
    server.create_service(Trigger, 'resent_probe', answer)
    cli = client.create_client(Trigger, 'resent_probe')
    waiting = rclpy.executors.SingleThreadedExecutor(context=context)
    waiting.add_node(client)     # the server is not spun until the test adds it
    assert cli.wait_for_service(timeout_sec=30.0)
    yield server, cli, waiting, calls
    waiting.shutdown()
    server.destroy_node()
    client.destroy_node()
    rclpy.try_shutdown(context=context)


def _spin_until(executor, pred, timeout):
    end = time.monotonic() + timeout
    while not pred() and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.02)
    return pred()


def test_an_unanswered_call_is_sent_again_and_answered(graph):
    server, cli, executor, calls = graph
    call = ResentCall(cli, Trigger.Request(), after=0.2, resends=3)
    _spin_until(executor, lambda: call.done() and False, 0.5)   # no server spinning: sent at 0 and 0.2 s
    assert call.result() is None
    executor.add_node(server)
    assert _spin_until(executor, call.done, 30.0)
    assert call.result().success
    _spin_until(executor, lambda: len(calls) >= 2, 10.0)
    assert len(calls) >= 2                                       # the server got the resent request too


def test_an_answered_call_is_not_sent_again(graph):
    server, cli, executor, calls = graph
    executor.add_node(server)
    call = ResentCall(cli, Trigger.Request(), after=5.0, resends=3)   # answered well within 5 s
    assert _spin_until(executor, call.done, 30.0)
    _spin_until(executor, lambda: call.done() and False, 0.6)
    assert call.done() and calls and len(calls) == 1
