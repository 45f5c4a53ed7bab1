from setuptools import find_packages, setup

package_name = 'flutter_controller'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['presets/*.yaml', 'config/*.yaml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='Flutter loop team',
    maintainer_email='flutter-loop@example.com',
    description='LQG flutter-suppression design, the controller interface and built-in controllers, the controller node, and the project CLI.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'controller_node = flutter_controller.controller_node:main',
            'flutter = flutter_controller.cli.main:main',
        ],
    },
)
