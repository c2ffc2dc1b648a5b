from setuptools import find_packages, setup

package_name = 'el_msgs_shim'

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
    description='Topic names, QoS profiles and validated encode/decode of the EL network messages.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [

        ],
    },
)
