from softhand_sim.testing import configure_pytest, reserve_ros_domain

reserve_ros_domain()


def pytest_configure(config):
    configure_pytest(config)
