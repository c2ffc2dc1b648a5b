from setuptools import find_packages, setup

package_name = 'el_topology'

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
    description=('The topology manager node: announces the switching sensing '
                 'and estimate graphs (el_core.graphs) and takes operator requests.'),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'topology_manager = el_topology.topology_node:main'
        ],
    },
)
