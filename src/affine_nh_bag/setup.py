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
    description='ROS-free library of affine_nh bags (rosbag2 layout, MCAP): writing, reading, repair, analysis; bag.sh and analyze.sh.',
    license='Apache-2.0',
)
