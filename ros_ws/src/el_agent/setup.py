from setuptools import find_packages, setup

package_name = 'el_agent'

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
    description=('The node of a follower Euler-Lagrange agent: its simulated arm, observer and controller '
                 '(el_core) on ROS topics.'),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'agent_node = el_agent.agent_node:main'
        ],
    },
)
