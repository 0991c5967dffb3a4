"""Each test process takes its own ROS domain (markers: pyproject.toml). A test that asks for
``graph_bag`` has the whole graph recorded while it runs; the bag is kept (its path printed beside the
nodes' logs) when the test fails, and removed when it passes."""

import os
import tempfile

import pytest

from softhand_sim.ros.domain import reserve_ros_domain

reserve_ros_domain()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    setattr(item, f'report_{report.when}', report)


@pytest.fixture
def graph_bag(request):
    """A recorder of every topic for the test's duration (started before the test's nodes); the bag's
    path. Kept where the nodes' logs are (the temporary directory) if the test fails."""
    from harness import NodeProcess

    fd, path = tempfile.mkstemp(prefix=f'{request.node.name[:60]}-', suffix='.mcap')
    os.close(fd)
    os.unlink(path)   # the recorder makes it
    rec = NodeProcess('softhand_sim', 'recorder', params={'out': path})
    yield path
    rec.stop()
    report = getattr(request.node, 'report_call', None)
    if report is not None and report.failed and os.path.exists(path):
        print(f'--- the graph of this test is recorded in {path} (recorder log {rec.log.name}) ---')
    else:
        for p in (path, rec.log.name):
            if os.path.exists(p):
                os.unlink(p)
