from setuptools import find_packages, setup

package_name = 'affine_nh_ros'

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
    maintainer='affine_nh maintainers',
    maintainer_email='maintainers@example.com',
    description='The ROS layer shared by the nodes: topics, QoS, message conversions, parameters, executor.',
    license='Apache-2.0',
)
