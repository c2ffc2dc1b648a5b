from glob import glob

from setuptools import find_packages, setup

package_name = 'el_bringup'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', ['config/fastdds.xml', 'config/fastdds_network.xml',
                                                   'config/fastdds_hosts.xml']),
        # The project's scenario files, so that an installed 'el run paper' finds them.
        ('share/' + package_name + '/scenarios', sorted(glob('../../../scenarios/*.yaml'))),
        ('share/' + package_name + '/scenarios/variants', sorted(glob('../../../scenarios/variants/*.yaml'))),
        ('share/' + package_name + '/scenarios/robots', sorted(glob('../../../scenarios/robots/*.yaml'))),
        ('share/' + package_name + '/scenarios/robots/urdf', sorted(glob('../../../scenarios/robots/urdf/*.urdf'))),
        ('share/' + package_name + '/deployments', sorted(glob('../../../deployments/*.yaml'))),
    ],
    install_requires=['setuptools'],
    extras_require={'test': ['pytest']},
    zip_safe=True,
    maintainer='EL developers',
    maintainer_email='dev@el-network.local',
    description='The launcher (a library), the command line el, the demo and the benchmarks; the scenario '
                'files and the Fast DDS profile.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'el = el_bringup.cli:main',
        ],
    },
)
