from setuptools import find_packages, setup

package_name = 'softhand_task'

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
    description='Pick-from-shelf state machine, task node and scripted startup of the softhand graph.',
    license='BSD-3-Clause',
    extras_require={'test': ['pytest', 'pytest-timeout']},
    entry_points={
        'console_scripts': [
            'task_node = softhand_task.ros.task_node:main',
        ],
    },
)
