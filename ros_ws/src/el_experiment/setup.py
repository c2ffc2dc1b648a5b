from setuptools import find_packages, setup

package_name = 'el_experiment'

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
    description='The experiment without ROS: scenario model and loader, sampled series, reference run, '
                'claims and metrics, gain theory.',
    license='Apache-2.0',
)
