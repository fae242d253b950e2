from glob import glob

from setuptools import find_packages, setup

package_name = 'pendubot_bringup'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/launch', glob('launch/*.py')),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/config/plants', glob('config/plants/*.yaml')),
        ('share/' + package_name + '/config/controller', glob('config/controller/*.yaml')),
        ('share/' + package_name + '/config/trajectories', glob('config/trajectories/*.json')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='pendubot maintainers',
    maintainer_email='pendubot@example.org',
    description=(
        'Pendubot bring-up: launch descriptions, configuration, and the graph launcher (pendubot '
        'up) that starts the nodes as separate processes.'),
    license='Apache-2.0',
    entry_points={'console_scripts': [
        'view = pendubot_bringup.view:main',
        'start_trial = pendubot_bringup.start_trial:main',
    ]},
)
