from setuptools import find_packages, setup

package_name = 'el_bag'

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
    description=("MCAP bags in rosbag2's layout without ROS: writer, reader, recovery of a killed "
                 "recorder's file, message definitions from the installed interface packages."),
    license='Apache-2.0',
)
