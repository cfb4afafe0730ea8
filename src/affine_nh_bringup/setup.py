from setuptools import find_packages, setup

package_name = 'affine_nh_bringup'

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
    description='The suite composed: plant, controller and trajectory nodes in one process on one executor.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'suite = affine_nh_bringup.suite:main',
        ],
    },
)
