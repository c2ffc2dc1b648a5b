from setuptools import find_packages, setup

package_name = 'el_recorder'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    extras_require={'test': ['pytest']},
    zip_safe=True,
    maintainer='EL developers',
    maintainer_email='dev@el-network.local',
    description='Records every message of a run to an MCAP bag in rosbag2 layout.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'recorder = el_recorder.recorder_node:main',
            'events = el_recorder.events_node:main',
            'watch = el_recorder.watch_node:main',
        ],
    },
)
