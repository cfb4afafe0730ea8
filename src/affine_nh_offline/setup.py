from setuptools import find_packages, setup

package_name = 'affine_nh_offline'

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
    description='Offline command line of affine_nh (scripts/simulate.sh): the core closed loop, its figures and, with --bag, a bag (no ROS imports).',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'simulate = affine_nh_offline.cli:main',
        ],
    },
)
