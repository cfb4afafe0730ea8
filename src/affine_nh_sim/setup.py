from setuptools import find_packages, setup

package_name = 'affine_nh_sim'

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
    description='Plant node and the bridges that can stand in its place (MAVLink vehicle bridge).',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'plant_node = affine_nh_sim.plant_node:main',
            'vehicle_bridge = affine_nh_sim.vehicle_bridge_node:main',
        ],
    },
)
