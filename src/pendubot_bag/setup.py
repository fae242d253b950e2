from setuptools import find_packages, setup

package_name = 'pendubot_bag'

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
        'rosbag2-compatible MCAP bags without rosbag2: writer, reader, reindex, info, and the '
        'bag_recorder and bag_player nodes (pendubot bag ...).'),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'bag_recorder = pendubot_bag.recorder:main',
            'bag_player = pendubot_bag.player:main',
        ],
    },
)
