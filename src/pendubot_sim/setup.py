from setuptools import find_packages, setup

package_name = 'pendubot_sim'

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
        'Pendubot simulator node (the model at a fixed step, publishing what the driver publishes) '
        'and a virtual Arduino on a pseudo-terminal.'),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'sim = pendubot_sim.sim_node:main',
            'virtual_arduino = pendubot_sim.virtual_arduino:main',
            'emulated_board = pendubot_sim.emulated_board:main',
        ],
    },
)
