from setuptools import find_packages, setup

package_name = 'softhand_sim'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='softhand developers',
    maintainer_email='softhand@example.org',
    description='Compliant underactuated hand emulator on PyBullet, scenes and teleoperation.',
    license='BSD-3-Clause',
    extras_require={'test': ['pytest', 'pytest-timeout']},
    entry_points={
        'console_scripts': [
            'sim_node = softhand_sim.ros.sim_node:main',
            'teleop_keyboard = softhand_sim.ros.teleop_keyboard:main',
            'teleop_joy = softhand_sim.ros.teleop_joy:main',
        ],
    },
)
