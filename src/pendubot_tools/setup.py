from setuptools import find_packages, setup

package_name = 'pendubot_tools'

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
        'The pendubot command and its tools: gain design, plots, identification, benchmarks, and '
        'ros2cli-like param/topic/service/run.'),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'pendubot = pendubot_tools.cli:main',
        ],
    },
)
