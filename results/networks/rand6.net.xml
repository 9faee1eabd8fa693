<?xml version="1.0" encoding="UTF-8"?>

<!-- generated on 2026-12-15T16:43:43.931209+00:00 by Eclipse SUMO netgenerate 1.28.0
<netgenerateConfiguration xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/netgenerateConfiguration.xsd">

    <random_network>
        <rand value="true"/>
        <rand.iterations value="6"/>
        <rand.max-distance value="110"/>
        <rand.min-distance value="60"/>
    </random_network>

    <output>
        <output-file value="rand6.net.xml"/>
    </output>

    <building_defaults>
        <default.lanenumber value="1"/>
    </building_defaults>

    <junctions>
        <no-turnarounds value="true"/>
    </junctions>

    <random_number>
        <seed value="11"/>
    </random_number>

</netgenerateConfiguration>
-->

<net version="1.20" junctionCornerDetail="5" limitTurnSpeed="5.50" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/net_file.xsd">

    <location netOffset="90.76,102.12" convBoundary="0.00,0.00,246.36,142.85" origBoundary="-90.76,-102.12,155.61,40.74" projParameter="!"/>

    <edge id=":1_0" function="internal">
        <lane id=":1_0_0" index="0" speed="13.89" length="15.09" shape="99.81,108.02 96.31,106.52 92.67,105.33 88.97,104.74 85.29,105.05"/>
    </edge>
    <edge id=":1_1" function="internal">
        <lane id=":1_1_0" index="0" speed="10.32" length="20.45" shape="99.81,108.02 95.21,105.11 92.30,101.34 91.09,96.73 91.57,91.28"/>
    </edge>
    <edge id=":1_2" function="internal">
        <lane id=":1_2_0" index="0" speed="7.39" length="18.14" shape="99.81,108.02 95.02,105.07 93.40,102.07 94.94,99.01 99.66,95.88"/>
    </edge>
    <edge id=":1_3" function="internal">
        <lane id=":1_3_0" index="0" speed="5.54" length="9.51" shape="101.09,98.75 98.61,100.39 97.79,101.99 98.64,103.57 101.15,105.11"/>
    </edge>
    <edge id=":1_4" function="internal">
        <lane id=":1_4_0" index="0" speed="13.89" length="17.05" shape="101.09,98.75 97.42,100.51 93.34,102.31 89.18,103.90 85.29,105.05"/>
    </edge>
    <edge id=":1_5" function="internal">
        <lane id=":1_5_0" index="0" speed="7.38" length="5.66" shape="101.09,98.75 95.76,100.65"/>
    </edge>
    <edge id=":1_12" function="internal">
        <lane id=":1_12_0" index="0" speed="7.38" length="12.50" shape="95.76,100.65 92.39,100.04 91.00,96.91 91.57,91.28"/>
    </edge>
    <edge id=":1_6" function="internal">
        <lane id=":1_6_0" index="0" speed="5.53" length="9.48" shape="94.69,91.99 94.39,94.93 95.12,96.56 96.88,96.88 99.66,95.88"/>
    </edge>
    <edge id=":1_7" function="internal">
        <lane id=":1_7_0" index="0" speed="9.19" length="16.03" shape="94.69,91.99 94.31,96.26 95.26,99.88 97.54,102.83 101.15,105.11"/>
    </edge>
    <edge id=":1_8" function="internal">
        <lane id=":1_8_0" index="0" speed="10.64" length="16.93" shape="94.69,91.99 93.13,97.10 91.04,100.98 88.43,103.63 85.29,105.05"/>
    </edge>
    <edge id=":1_9" function="internal">
        <lane id=":1_9_0" index="0" speed="9.50" length="13.36" shape="84.55,101.94 86.82,100.84 88.74,98.70 90.33,95.51 91.57,91.28"/>
    </edge>
    <edge id=":1_10" function="internal">
        <lane id=":1_10_0" index="0" speed="13.89" length="16.31" shape="84.55,101.94 88.34,100.82 92.26,99.32 96.10,97.61 99.66,95.88"/>
    </edge>
    <edge id=":1_11" function="internal">
        <lane id=":1_11_0" index="0" speed="13.89" length="3.30" shape="84.55,101.94 87.85,101.71"/>
    </edge>
    <edge id=":1_13" function="internal">
        <lane id=":1_13_0" index="0" speed="13.89" length="13.82" shape="87.85,101.71 88.56,101.66 92.97,102.32 97.32,103.58 101.15,105.11"/>
    </edge>
    <edge id=":2_0" function="internal">
        <lane id=":2_0_0" index="0" speed="13.89" length="15.80" shape="161.10,133.43 157.28,132.79 153.37,131.83 149.53,130.60 145.94,129.14"/>
    </edge>
    <edge id=":2_1" function="internal">
        <lane id=":2_1_0" index="0" speed="7.71" length="4.60" shape="161.10,133.43 157.04,132.30 156.75,132.05"/>
    </edge>
    <edge id=":2_6" function="internal">
        <lane id=":2_6_0" index="0" speed="7.71" length="10.35" shape="156.75,132.05 154.58,130.17 153.70,127.02 154.42,122.87"/>
    </edge>
    <edge id=":2_2" function="internal">
        <lane id=":2_2_0" index="0" speed="6.14" length="9.06" shape="157.46,123.86 157.03,126.38 157.56,128.28 159.05,129.58 161.51,130.26"/>
    </edge>
    <edge id=":2_3" function="internal">
        <lane id=":2_3_0" index="0" speed="7.86" length="14.86" shape="157.46,123.86 155.62,127.63 153.09,129.77 149.86,130.27 145.94,129.14"/>
    </edge>
    <edge id=":2_4" function="internal">
        <lane id=":2_4_0" index="0" speed="6.34" length="9.26" shape="147.28,126.23 149.70,126.92 151.70,126.59 153.27,125.24 154.42,122.87"/>
    </edge>
    <edge id=":2_5" function="internal">
        <lane id=":2_5_0" index="0" speed="13.89" length="14.85" shape="147.28,126.23 150.72,127.64 154.24,128.78 157.83,129.65 161.51,130.26"/>
    </edge>
    <edge id=":6_0" function="internal">
        <lane id=":6_0_0" index="0" speed="6.48" length="14.24" shape="169.31,61.10 173.57,59.54 176.11,59.99 176.93,62.43 176.01,66.88"/>
    </edge>
    <edge id=":6_1" function="internal">
        <lane id=":6_1_0" index="0" speed="4.11" length="4.75" shape="172.97,65.89 173.28,64.41 173.00,63.59 172.16,63.45 170.74,63.97"/>
    </edge>

    <edge id="-19" from="18" to="1" priority="-1">
        <lane id="-19_0" index="0" speed="13.89" length="93.95" shape="115.41,0.35 94.69,91.99"/>
    </edge>
    <edge id="-20" from="6" to="2" priority="-1">
        <lane id="-20_0" index="0" speed="13.89" length="59.92" shape="176.01,66.88 157.46,123.86"/>
    </edge>
    <edge id="-24" from="23" to="2" priority="-1">
        <lane id="-24_0" index="0" speed="13.89" length="85.76" shape="246.15,144.44 161.10,133.43"/>
    </edge>
    <edge id="-3" from="2" to="1" priority="-1">
        <lane id="-3_0" index="0" speed="13.89" length="50.73" shape="145.94,129.14 99.81,108.02"/>
    </edge>
    <edge id="-5" from="4" to="1" priority="-1">
        <lane id="-5_0" index="0" speed="13.89" length="87.24" shape="-0.37,121.91 84.55,101.94"/>
    </edge>
    <edge id="-7" from="6" to="1" priority="-1">
        <lane id="-7_0" index="0" speed="13.89" length="77.84" shape="170.74,63.97 101.09,98.75"/>
    </edge>
    <edge id="19" from="1" to="18" priority="-1">
        <lane id="19_0" index="0" speed="13.89" length="93.95" shape="91.57,91.28 112.29,-0.35"/>
    </edge>
    <edge id="20" from="2" to="6" priority="-1">
        <lane id="20_0" index="0" speed="13.89" length="59.92" shape="154.42,122.87 172.97,65.89"/>
    </edge>
    <edge id="24" from="2" to="23" priority="-1">
        <lane id="24_0" index="0" speed="13.89" length="85.76" shape="161.51,130.26 246.57,141.26"/>
    </edge>
    <edge id="3" from="1" to="2" priority="-1">
        <lane id="3_0" index="0" speed="13.89" length="50.73" shape="101.15,105.11 147.28,126.23"/>
    </edge>
    <edge id="5" from="1" to="4" priority="-1">
        <lane id="5_0" index="0" speed="13.89" length="87.24" shape="85.29,105.05 0.37,125.03"/>
    </edge>
    <edge id="7" from="1" to="6" priority="-1">
        <lane id="7_0" index="0" speed="13.89" length="77.84" shape="99.66,95.88 169.31,61.10"/>
    </edge>

    <junction id="1" type="priority" x="90.76" y="102.12" incLanes="-3_0 -7_0 -19_0 -5_0" intLanes=":1_0_0 :1_1_0 :1_2_0 :1_3_0 :1_4_0 :1_12_0 :1_6_0 :1_7_0 :1_8_0 :1_9_0 :1_10_0 :1_13_0" shape="99.15,109.48 101.81,103.66 100.19,102.53 99.99,101.96 100.19,101.37 100.80,100.78 101.81,100.18 98.95,94.45 97.06,95.01 96.49,94.82 96.16,94.31 96.08,93.48 96.25,92.34 90.01,90.93 89.31,93.56 88.51,95.77 87.59,97.56 86.56,98.92 85.43,99.86 84.19,100.38 85.65,106.61 88.55,106.07 90.74,106.01 92.57,106.37 94.35,107.11 96.44,108.16">
        <request index="0"  response="000000010000" foes="000100010000" cont="0"/>
        <request index="1"  response="111000110000" foes="111100110000" cont="0"/>
        <request index="2"  response="110011110000" foes="110111110000" cont="0"/>
        <request index="3"  response="000000000000" foes="100010000000" cont="0"/>
        <request index="4"  response="000000000000" foes="100110000111" cont="0"/>
        <request index="5"  response="011000000000" foes="111110000110" cont="1"/>
        <request index="6"  response="010000000000" foes="010000000100" cont="0"/>
        <request index="7"  response="110000111000" foes="110000111100" cont="0"/>
        <request index="8"  response="110000110111" foes="110000110111" cont="0"/>
        <request index="9"  response="000000000000" foes="000000100010" cont="0"/>
        <request index="10" response="000000000000" foes="000111100110" cont="0"/>
        <request index="11" response="000000111000" foes="000110111110" cont="1"/>
    </junction>
    <junction id="18" type="dead_end" x="113.85" y="0.00" incLanes="19_0" intLanes="" shape="113.85,0.00 110.73,-0.71 113.85,0.00"/>
    <junction id="2" type="priority" x="153.51" y="130.84" incLanes="-24_0 -20_0 3_0" intLanes=":2_0_0 :2_6_0 :2_2_0 :2_3_0 :2_4_0 :2_5_0" shape="160.89,135.02 161.71,128.67 159.65,127.97 159.05,127.34 158.74,126.53 158.72,125.53 158.99,124.36 152.90,122.38 151.76,124.45 151.00,125.01 150.11,125.25 149.09,125.17 147.94,124.77 145.28,130.59 148.44,132.02 150.82,133.01 152.83,133.68 154.91,134.16 157.45,134.57">
        <request index="0" response="000000" foes="001000" cont="0"/>
        <request index="1" response="110000" foes="111000" cont="1"/>
        <request index="2" response="100000" foes="100000" cont="0"/>
        <request index="3" response="100011" foes="100011" cont="0"/>
        <request index="4" response="000000" foes="000010" cont="0"/>
        <request index="5" response="000000" foes="001110" cont="0"/>
    </junction>
    <junction id="23" type="dead_end" x="246.36" y="142.85" incLanes="24_0" intLanes="" shape="246.36,142.85 246.77,139.68 246.36,142.85"/>
    <junction id="4" type="dead_end" x="0.00" y="123.47" incLanes="5_0" intLanes="" shape="-0.00,123.47 0.73,126.58 -0.00,123.47"/>
    <junction id="6" type="priority" x="176.86" y="59.12" incLanes="7_0 20_0" intLanes=":6_0_0 :6_1_0" shape="168.59,59.67 171.45,65.40 177.54,67.38 178.60,63.13 178.65,60.06 177.67,58.18 175.66,57.49 172.64,57.99">
        <request index="0" response="00" foes="00" cont="0"/>
        <request index="1" response="00" foes="00" cont="0"/>
    </junction>

    <junction id=":1_12_0" type="internal" x="95.76" y="100.65" incLanes=":1_5_0 -5_0" intLanes=":1_1_0 :1_2_0 :1_7_0 :1_8_0 :1_9_0 :1_10_0"/>
    <junction id=":1_13_0" type="internal" x="87.85" y="101.71" incLanes=":1_11_0 -7_0" intLanes=":1_1_0 :1_2_0 :1_3_0 :1_4_0 :1_7_0 :1_8_0"/>
    <junction id=":2_6_0" type="internal" x="156.75" y="132.05" incLanes=":2_1_0 3_0" intLanes=":2_3_0 :2_4_0 :2_5_0"/>

    <connection from="-19" to="7" fromLane="0" toLane="0" via=":1_6_0" dir="r" state="m"/>
    <connection from="-19" to="3" fromLane="0" toLane="0" via=":1_7_0" dir="R" state="m"/>
    <connection from="-19" to="5" fromLane="0" toLane="0" via=":1_8_0" dir="l" state="m"/>
    <connection from="-20" to="24" fromLane="0" toLane="0" via=":2_2_0" dir="r" state="m"/>
    <connection from="-20" to="-3" fromLane="0" toLane="0" via=":2_3_0" dir="l" state="m"/>
    <connection from="-24" to="-3" fromLane="0" toLane="0" via=":2_0_0" dir="s" state="M"/>
    <connection from="-24" to="20" fromLane="0" toLane="0" via=":2_1_0" dir="l" state="m"/>
    <connection from="-3" to="5" fromLane="0" toLane="0" via=":1_0_0" dir="s" state="m"/>
    <connection from="-3" to="19" fromLane="0" toLane="0" via=":1_1_0" dir="L" state="m"/>
    <connection from="-3" to="7" fromLane="0" toLane="0" via=":1_2_0" dir="l" state="m"/>
    <connection from="-5" to="19" fromLane="0" toLane="0" via=":1_9_0" dir="r" state="M"/>
    <connection from="-5" to="7" fromLane="0" toLane="0" via=":1_10_0" dir="s" state="M"/>
    <connection from="-5" to="3" fromLane="0" toLane="0" via=":1_11_0" dir="L" state="m"/>
    <connection from="-7" to="3" fromLane="0" toLane="0" via=":1_3_0" dir="r" state="M"/>
    <connection from="-7" to="5" fromLane="0" toLane="0" via=":1_4_0" dir="s" state="M"/>
    <connection from="-7" to="19" fromLane="0" toLane="0" via=":1_5_0" dir="l" state="m"/>
    <connection from="20" to="-7" fromLane="0" toLane="0" via=":6_1_0" dir="r" state="M"/>
    <connection from="3" to="20" fromLane="0" toLane="0" via=":2_4_0" dir="r" state="M"/>
    <connection from="3" to="24" fromLane="0" toLane="0" via=":2_5_0" dir="s" state="M"/>
    <connection from="7" to="-20" fromLane="0" toLane="0" via=":6_0_0" dir="l" state="M"/>

    <connection from=":1_0" to="5" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":1_1" to="19" fromLane="0" toLane="0" dir="L" state="M"/>
    <connection from=":1_2" to="7" fromLane="0" toLane="0" dir="l" state="M"/>
    <connection from=":1_3" to="3" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":1_4" to="5" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":1_5" to="19" fromLane="0" toLane="0" via=":1_12_0" dir="l" state="m"/>
    <connection from=":1_12" to="19" fromLane="0" toLane="0" dir="l" state="M"/>
    <connection from=":1_6" to="7" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":1_7" to="3" fromLane="0" toLane="0" dir="R" state="M"/>
    <connection from=":1_8" to="5" fromLane="0" toLane="0" dir="l" state="M"/>
    <connection from=":1_9" to="19" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":1_10" to="7" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":1_11" to="3" fromLane="0" toLane="0" via=":1_13_0" dir="L" state="m"/>
    <connection from=":1_13" to="3" fromLane="0" toLane="0" dir="L" state="M"/>
    <connection from=":2_0" to="-3" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":2_1" to="20" fromLane="0" toLane="0" via=":2_6_0" dir="l" state="m"/>
    <connection from=":2_6" to="20" fromLane="0" toLane="0" dir="l" state="M"/>
    <connection from=":2_2" to="24" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":2_3" to="-3" fromLane="0" toLane="0" dir="l" state="M"/>
    <connection from=":2_4" to="20" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":2_5" to="24" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":6_0" to="-20" fromLane="0" toLane="0" dir="l" state="M"/>
    <connection from=":6_1" to="-7" fromLane="0" toLane="0" dir="r" state="M"/>

</net>
