from glob import glob
import os

from setuptools import find_packages, setup

package_name = 'rms_rate_governor'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        (os.path.join('share', package_name), ['package.xml']),
        (os.path.join('share', package_name, 'launch'), glob('launch/*.launch.py')),
        (os.path.join('share', package_name, 'config'), glob('config/*.yaml')),
        (os.path.join('share', package_name, 'urdf'), glob('urdf/*.urdf')),
        (os.path.join('share', package_name, 'security'), glob('security/*.xml')),
        (os.path.join('share', package_name, 'bags', 'srms_32k_session'),
         glob('test/bags/srms_32k_session/*')),
        (os.path.join('share', package_name, 'bags', 'faults'), glob('test/bags/faults/*')),
        (os.path.join('share', package_name, 'bags', 'srms_32k_berthing'),
         glob('test/bags/srms_32k_berthing/*')),
        (os.path.join('share', package_name, 'bags', 'ssrms_20t_session'),
         glob('test/bags/ssrms_20t_session/*')),
        (os.path.join('share', package_name, 'bags', 'srms_brake_tests'),
         glob('test/bags/srms_brake_tests/*.yaml')),
    ] + [
        (os.path.join('share', package_name, 'bags', 'srms_brake_tests', os.path.basename(d)),
         glob(os.path.join(d, '*')))
        for d in sorted(glob('test/bags/srms_brake_tests/stop_*'))
    ],
    install_requires=['setuptools', 'numpy', 'PyYAML', 'rosbags', 'matplotlib'],
    zip_safe=True,
    maintainer='rms_rate_governor developers',
    maintainer_email='rms-rate-governor@example.com',
    description='Payload rate governor for zero-g manipulators (Ross and McDermott).',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'rate_governor = rms_rate_governor.ros.entry:main',
            'rms_rate_limit = rms_rate_governor.tools.rate_limit:main',
            'rms_governor_demo = rms_rate_governor.tools.demo:main',
            'rms_bag_replay = rms_rate_governor.bags.replay:main',
            'rms_bag_report = rms_rate_governor.bags.report:main',
            'rms_make_bags = rms_rate_governor.bags.generate:main',
            'rms_brake_sim = rms_rate_governor.sim.campaign:main',
            'rms_brake_fit = rms_rate_governor.tools.brake_fit:main',
            'rms_make_brake_tests = rms_rate_governor.tools.brake_tests:main',
        ],
    },
)
