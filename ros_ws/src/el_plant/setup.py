from setuptools import find_packages, setup

package_name = 'el_plant'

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
    description=("A plant node: one agent's arm in its own process, "
                 "on ros2_control's joint_states and effort command topics."),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'plant_node = el_plant.plant_node:main'
        ],
    },
)
