from setuptools import find_packages, setup

package_name = 'softhand_planner'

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
    description='MVBB grasp planning, grasp database and scene filtering for underactuated hands.',
    license='BSD-3-Clause',
    extras_require={'test': ['pytest', 'pytest-timeout']},
    entry_points={
        'console_scripts': [
            'planner_node = softhand_planner.ros.planner_node:main',
            'grasp_db = softhand_planner.database.cli:main',
        ],
    },
)
