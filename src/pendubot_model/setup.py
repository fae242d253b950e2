from setuptools import find_packages, setup

package_name = 'pendubot_model'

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
        'Pendubot plant model: parameter sets and their conversions, dynamics D C g and friction, '
        'energy, equilibria, linearisation, RK4 integrator. Pure Python, no ROS.'),
    license='Apache-2.0',
)
