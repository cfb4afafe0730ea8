from setuptools import find_packages, setup

package_name = 'affine_nh_bag'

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
    description='MCAP recording (rosbag2 layout), replay, repair, and analysis of affine_nh runs.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'recorder_node = affine_nh_bag.recorder_node:main',
            'replay_node = affine_nh_bag.replay_node:main',
        ],
    },
)
