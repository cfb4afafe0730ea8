from setuptools import find_packages, setup

package_name = 'affine_nh_core'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['parameters.yaml']},  # the parameter schema (affine_nh_core.schema)
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='affine_nh maintainers',
    maintainer_email='maintainers@example.com',
    description='Mathematics of affine_nh: constrained models, exact plant, adaptive controller, references, offline closed loop (no ROS imports).',
    license='Apache-2.0',
)
