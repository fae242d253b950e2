from setuptools import find_packages, setup

package_name = 'pendubot_common'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['fastdds_loopback.xml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='pendubot maintainers',
    maintainer_email='pendubot@example.org',
    description='ROS plumbing shared by the pendubot nodes: spinning, shutdown, executor choice.',
    license='Apache-2.0',
    entry_points={'console_scripts': []},
)
