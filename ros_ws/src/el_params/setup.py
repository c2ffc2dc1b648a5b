from setuptools import find_packages, setup

package_name = 'el_params'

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
    maintainer='EL developers',
    maintainer_email='dev@el-network.local',
    description='The ranges and units of every parameter of the experiment, shared by the scenario loader '
                'and the nodes.',
    license='Apache-2.0',
)
