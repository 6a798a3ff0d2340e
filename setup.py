from glob import glob

from setuptools import find_packages, setup

package_name = 'tvsl_control'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(include=['tvsl_control', 'tvsl_control.*']),  # benchmarks/, tools/ stay beside it
    package_data={package_name: ['urdf/*.urdf', 'nodes/fastdds.xml', 'data/timing/*.npz']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/urdf', glob('tvsl_control/urdf/*.urdf')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='tvsl_control maintainers',
    maintainer_email='tvsl_control@example.com',
    description='Time-varying switching-line and discrete sliding-mode control of robot arms',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'arm_sim = tvsl_control.nodes.arm_sim:main',
            'smc_controller = tvsl_control.nodes.smc_controller:main',
            'mcap_recorder = tvsl_control.nodes.mcap_recorder:main',
            'bag_play = tvsl_control.nodes.bag_play:main',
            'itae_report = tvsl_control.cli.itae_report:main',
            'tvsl_design = tvsl_control.cli.tvsl_design:main',
            'tvsl_demo = tvsl_control.cli.tvsl_demo:main',
            'tvsl_study = tvsl_control.cli.tvsl_study:main',
        ],
    },
)
