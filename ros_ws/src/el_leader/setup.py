from setuptools import find_packages, setup

package_name = 'el_leader'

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
    description=('The leader node: publishes the reference '
                 'trajectory (el_core.trajectories) and paces lockstep runs.'),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'leader_node = el_leader.leader_node:main'
        ],
    },
)
