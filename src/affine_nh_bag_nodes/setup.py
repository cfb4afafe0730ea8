from setuptools import find_packages, setup

package_name = 'affine_nh_bag_nodes'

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
    description='ROS nodes over the affine_nh_bag library: recorder_node and replay_node.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'recorder_node = affine_nh_bag_nodes.recorder_node:main',
            'replay_node = affine_nh_bag_nodes.replay_node:main',
        ],
    },
)
