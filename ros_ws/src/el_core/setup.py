from setuptools import find_packages, setup

package_name = 'el_core'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    # The compiled plant step's source, built on the target machine at first use (el_core.native).
    package_data={'el_core.native': ['urdf_period.c']},
    install_requires=['setuptools'],
    extras_require={'test': ['pytest']},
    zip_safe=False,
    maintainer='EL developers',
    maintainer_email='dev@el-network.local',
    description=("The ROS-free core: agent models, finite-time observer, model-independent controller, "
                 "follower step, inbox, step drivers, journal, leader trajectories, switching graphs, "
                 "topology announcer, parameter ranges."),
    license='Apache-2.0',
    # The laws this package ships, registered as any plugin's are (el_core.control_laws).
    entry_points={
        'el_network.controllers': [
            'sign = el_core.control_laws:PaperSign',
            'continuous = el_core.control_laws:PaperContinuous',
            'computed_torque = el_core.control_laws:ComputedTorque',
            'slotine_li = el_core.control_laws:SlotineLi',
        ],
    },
)
