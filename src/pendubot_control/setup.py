from setuptools import find_packages, setup

package_name = 'pendubot_control'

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
    maintainer='pendubot maintainers',
    maintainer_email='pendubot@example.org',
    description=(
        'Pendubot controllers (balance, swing-up, sub-optimal law, velocity estimation, mode state '
        'machine, identification) and the controller and supervisor nodes.'),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'controller = pendubot_control.controller_node:main',
            'supervisor = pendubot_control.supervisor_node:main',
        ],
    },
)
