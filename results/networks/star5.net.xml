<?xml version="1.0" encoding="UTF-8"?>

<!-- generated on 2026-12-15T16:43:43.791967+00:00 by Eclipse SUMO netconvert 1.28.0
<netconvertConfiguration xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/netconvertConfiguration.xsd">

    <input>
        <node-files value="/tmp/star5.nod.xml"/>
        <edge-files value="/tmp/star5.edg.xml"/>
    </input>

    <output>
        <output-file value="star5.net.xml"/>
    </output>

    <junctions>
        <no-turnarounds value="true"/>
    </junctions>

</netconvertConfiguration>
-->

<net version="1.20" junctionCornerDetail="5" limitTurnSpeed="5.50" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/net_file.xsd">

    <location netOffset="69.30,75.20" convBoundary="0.00,0.00,149.30,152.50" origBoundary="-69.30,-75.20,80.00,77.30" projParameter="!"/>

    <edge id=":C_0" function="internal">
        <lane id=":C_0_0" index="0" speed="6.20" length="9.72" shape="69.87,83.51 68.80,81.15 67.19,79.96 65.01,79.95 62.29,81.10"/>
    </edge>
    <edge id=":C_1" function="internal">
        <lane id=":C_1_0" index="0" speed="13.89" length="15.34" shape="69.87,83.51 68.51,79.97 66.48,76.68 63.93,73.77 60.99,71.33"/>
    </edge>
    <edge id=":C_2" function="internal">
        <lane id=":C_2_0" index="0" speed="13.89" length="17.13" shape="69.87,83.51 69.22,79.49 69.17,75.00 69.69,70.54 70.73,66.60"/>
    </edge>
    <edge id=":C_3" function="internal">
        <lane id=":C_3_0" index="0" speed="7.68" length="15.60" shape="69.87,83.51 69.37,79.17 70.54,76.08 73.38,74.22 77.87,73.60"/>
    </edge>
    <edge id=":C_4" function="internal">
        <lane id=":C_4_0" index="0" speed="6.10" length="9.38" shape="77.87,76.80 75.13,77.17 73.40,78.27 72.68,80.11 72.96,82.68"/>
    </edge>
    <edge id=":C_5" function="internal">
        <lane id=":C_5_0" index="0" speed="13.89" length="16.32" shape="77.87,76.80 73.94,77.12 69.83,78.01 65.85,79.37 62.29,81.10"/>
    </edge>
    <edge id=":C_6" function="internal">
        <lane id=":C_6_0" index="0" speed="13.89" length="3.55" shape="77.87,76.80 74.34,76.42"/>
    </edge>
    <edge id=":C_7" function="internal">
        <lane id=":C_7_0" index="0" speed="7.52" length="3.09" shape="77.87,76.80 74.82,76.37"/>
    </edge>
    <edge id=":C_20" function="internal">
        <lane id=":C_20_0" index="0" speed="13.89" length="14.38" shape="74.34,76.42 73.70,76.35 69.09,75.14 64.66,73.40 60.99,71.33"/>
    </edge>
    <edge id=":C_21" function="internal">
        <lane id=":C_21_0" index="0" speed="7.52" length="12.65" shape="74.82,76.37 73.35,76.16 70.66,74.25 69.78,71.06 70.73,66.60"/>
    </edge>
    <edge id=":C_8" function="internal">
        <lane id=":C_8_0" index="0" speed="5.88" length="9.11" shape="73.74,67.69 73.19,70.28 73.70,72.12 75.26,73.23 77.87,73.60"/>
    </edge>
    <edge id=":C_9" function="internal">
        <lane id=":C_9_0" index="0" speed="13.89" length="15.22" shape="73.74,67.69 72.71,71.34 72.22,75.14 72.29,78.96 72.96,82.68"/>
    </edge>
    <edge id=":C_10" function="internal">
        <lane id=":C_10_0" index="0" speed="13.89" length="17.87" shape="73.74,67.69 71.84,71.42 68.99,75.22 65.66,78.61 62.29,81.10"/>
    </edge>
    <edge id=":C_11" function="internal">
        <lane id=":C_11_0" index="0" speed="7.83" length="16.23" shape="73.74,67.69 71.57,71.68 68.73,73.61 65.20,73.50 60.99,71.33"/>
    </edge>
    <edge id=":C_12" function="internal">
        <lane id=":C_12_0" index="0" speed="6.28" length="10.01" shape="62.83,68.71 65.45,70.07 67.65,70.17 69.40,69.02 70.73,66.60"/>
    </edge>
    <edge id=":C_13" function="internal">
        <lane id=":C_13_0" index="0" speed="13.89" length="16.02" shape="62.83,68.71 66.20,70.69 70.01,72.23 73.99,73.24 77.87,73.60"/>
    </edge>
    <edge id=":C_14" function="internal">
        <lane id=":C_14_0" index="0" speed="13.89" length="17.50" shape="62.83,68.71 65.96,71.43 68.95,74.96 71.41,78.86 72.96,82.68"/>
    </edge>
    <edge id=":C_15" function="internal">
        <lane id=":C_15_0" index="0" speed="7.45" length="16.23" shape="62.83,68.71 66.34,71.97 67.42,75.12 66.07,78.16 62.29,81.10"/>
    </edge>
    <edge id=":C_16" function="internal">
        <lane id=":C_16_0" index="0" speed="5.77" length="9.16" shape="60.69,78.32 62.82,76.67 63.58,74.95 62.97,73.17 60.99,71.33"/>
    </edge>
    <edge id=":C_17" function="internal">
        <lane id=":C_17_0" index="0" speed="13.89" length="15.71" shape="60.69,78.32 63.84,76.10 66.69,73.29 69.05,70.06 70.73,66.60"/>
    </edge>
    <edge id=":C_18" function="internal">
        <lane id=":C_18_0" index="0" speed="13.89" length="17.96" shape="60.69,78.32 64.50,76.53 69.03,75.02 73.69,73.99 77.87,73.60"/>
    </edge>
    <edge id=":C_19" function="internal">
        <lane id=":C_19_0" index="0" speed="7.39" length="5.05" shape="60.69,78.32 64.03,77.50 65.62,77.76"/>
    </edge>
    <edge id=":C_22" function="internal">
        <lane id=":C_22_0" index="0" speed="7.39" length="9.30" shape="65.62,77.76 67.81,78.12 71.10,79.92 72.96,82.68"/>
    </edge>

    <edge id="in0" from="a0" to="C" priority="-1">
        <lane id="in0_0" index="0" speed="13.89" length="71.43" shape="149.30,76.80 77.87,76.80"/>
    </edge>
    <edge id="in1" from="a1" to="C" priority="-1">
        <lane id="in1_0" index="0" speed="13.89" length="71.85" shape="88.45,152.91 69.87,83.51"/>
    </edge>
    <edge id="in2" from="a2" to="C" priority="-1">
        <lane id="in2_0" index="0" speed="13.89" length="70.99" shape="-0.80,113.81 60.69,78.32"/>
    </edge>
    <edge id="in3" from="a3" to="C" priority="-1">
        <lane id="in3_0" index="0" speed="13.89" length="70.96" shape="4.72,27.99 62.83,68.71"/>
    </edge>
    <edge id="in4" from="a4" to="C" priority="-1">
        <lane id="in4_0" index="0" speed="13.89" length="71.46" shape="98.20,0.55 73.74,67.69"/>
    </edge>
    <edge id="out0" from="C" to="a0" priority="-1">
        <lane id="out0_0" index="0" speed="13.89" length="71.43" shape="77.87,73.60 149.30,73.60"/>
    </edge>
    <edge id="out1" from="C" to="a1" priority="-1">
        <lane id="out1_0" index="0" speed="13.89" length="71.85" shape="72.96,82.68 91.55,152.09"/>
    </edge>
    <edge id="out2" from="C" to="a2" priority="-1">
        <lane id="out2_0" index="0" speed="13.89" length="70.99" shape="62.29,81.10 0.80,116.59"/>
    </edge>
    <edge id="out3" from="C" to="a3" priority="-1">
        <lane id="out3_0" index="0" speed="13.89" length="70.96" shape="60.99,71.33 2.88,30.61"/>
    </edge>
    <edge id="out4" from="C" to="a4" priority="-1">
        <lane id="out4_0" index="0" speed="13.89" length="71.46" shape="70.73,66.60 95.20,-0.55"/>
    </edge>

    <junction id="C" type="priority" x="69.30" y="75.20" incLanes="in1_0 in0_0 in4_0 in3_0 in2_0" intLanes=":C_0_0 :C_1_0 :C_2_0 :C_3_0 :C_4_0 :C_5_0 :C_20_0 :C_21_0 :C_8_0 :C_9_0 :C_10_0 :C_11_0 :C_12_0 :C_13_0 :C_14_0 :C_15_0 :C_16_0 :C_17_0 :C_18_0 :C_22_0" shape="68.32,83.92 74.50,82.26 74.42,80.12 74.83,79.37 75.54,78.83 76.56,78.51 77.87,78.40 77.87,72.00 75.80,71.58 75.21,71.06 74.92,70.33 74.93,69.39 75.24,68.24 69.23,66.05 67.95,68.04 67.10,68.46 66.12,68.49 65.00,68.14 63.75,67.40 60.08,72.64 61.51,74.14 61.67,74.86 61.45,75.57 60.85,76.26 59.89,76.94 63.09,82.48 65.54,81.56 66.50,81.63 67.28,82.04 67.89,82.81">
        <request index="0"  response="00000000010000100000" foes="00001000010000100000" cont="0"/>
        <request index="1"  response="11110000010001100000" foes="11111000110001100000" cont="0"/>
        <request index="2"  response="11100100000011100000" foes="11100111110011100000" cont="0"/>
        <request index="3"  response="11000110001111100000" foes="11000110001111100000" cont="0"/>
        <request index="4"  response="00000000000000000000" foes="10000100001000000000" cont="0"/>
        <request index="5"  response="00000000000000000000" foes="10001100011000001111" cont="0"/>
        <request index="6"  response="01110000000000000000" foes="01111100111000001110" cont="1"/>
        <request index="7"  response="01100000000000000000" foes="01100011111000001100" cont="1"/>
        <request index="8"  response="01000000000000000000" foes="01000010000000001000" cont="0"/>
        <request index="9"  response="11000100000011110000" foes="11000110000011111000" cont="0"/>
        <request index="10" response="11000000000011100100" foes="11001110000011100111" cont="0"/>
        <request index="11" response="00110100000011000110" foes="00111110000011000110" cont="0"/>
        <request index="12" response="00100000000010000100" foes="00100000000010000100" cont="0"/>
        <request index="13" response="01100000111110000100" foes="01100000111110001100" cont="0"/>
        <request index="14" response="11100000010001110000" foes="11100000111001111100" cont="0"/>
        <request index="15" response="11100000110001100011" foes="11100000110001100011" cont="0"/>
        <request index="16" response="00000000000000000000" foes="00000000100001000010" cont="0"/>
        <request index="17" response="00000000000000000000" foes="00001111100011000110" cont="0"/>
        <request index="18" response="00000000000000000000" foes="00001110011111001110" cont="0"/>
        <request index="19" response="00000000000000110000" foes="00001100011000111110" cont="1"/>
    </junction>
    <junction id="a0" type="dead_end" x="149.30" y="75.20" incLanes="out0_0" intLanes="" shape="149.30,75.20 149.30,72.00 149.30,75.20"/>
    <junction id="a1" type="dead_end" x="90.00" y="152.50" incLanes="out1_0" intLanes="" shape="90.00,152.50 93.09,151.67 90.00,152.50"/>
    <junction id="a2" type="dead_end" x="0.00" y="115.20" incLanes="out2_0" intLanes="" shape="-0.00,115.20 1.60,117.97 -0.00,115.20"/>
    <junction id="a3" type="dead_end" x="3.80" y="29.30" incLanes="out3_0" intLanes="" shape="3.80,29.30 1.96,31.92 3.80,29.30"/>
    <junction id="a4" type="dead_end" x="96.70" y="0.00" incLanes="out4_0" intLanes="" shape="96.70,0.00 93.69,-1.10 96.70,0.00"/>

    <junction id=":C_20_0" type="internal" x="74.34" y="76.42" incLanes=":C_6_0 in2_0" intLanes=":C_1_0 :C_2_0 :C_3_0 :C_9_0 :C_10_0 :C_11_0 :C_14_0 :C_15_0 :C_16_0 :C_17_0 :C_18_0"/>
    <junction id=":C_21_0" type="internal" x="74.82" y="76.37" incLanes=":C_7_0 in2_0" intLanes=":C_2_0 :C_3_0 :C_9_0 :C_10_0 :C_11_0 :C_12_0 :C_13_0 :C_17_0 :C_18_0"/>
    <junction id=":C_22_0" type="internal" x="65.62" y="77.76" incLanes=":C_19_0 in0_0" intLanes=":C_1_0 :C_2_0 :C_3_0 :C_4_0 :C_5_0 :C_9_0 :C_10_0 :C_14_0 :C_15_0"/>

    <connection from="in0" to="out1" fromLane="0" toLane="0" via=":C_4_0" dir="r" state="M"/>
    <connection from="in0" to="out2" fromLane="0" toLane="0" via=":C_5_0" dir="s" state="M"/>
    <connection from="in0" to="out3" fromLane="0" toLane="0" via=":C_6_0" dir="L" state="m"/>
    <connection from="in0" to="out4" fromLane="0" toLane="0" via=":C_7_0" dir="l" state="m"/>
    <connection from="in1" to="out2" fromLane="0" toLane="0" via=":C_0_0" dir="r" state="m"/>
    <connection from="in1" to="out3" fromLane="0" toLane="0" via=":C_1_0" dir="R" state="m"/>
    <connection from="in1" to="out4" fromLane="0" toLane="0" via=":C_2_0" dir="s" state="m"/>
    <connection from="in1" to="out0" fromLane="0" toLane="0" via=":C_3_0" dir="l" state="m"/>
    <connection from="in2" to="out3" fromLane="0" toLane="0" via=":C_16_0" dir="r" state="M"/>
    <connection from="in2" to="out4" fromLane="0" toLane="0" via=":C_17_0" dir="R" state="M"/>
    <connection from="in2" to="out0" fromLane="0" toLane="0" via=":C_18_0" dir="s" state="M"/>
    <connection from="in2" to="out1" fromLane="0" toLane="0" via=":C_19_0" dir="l" state="m"/>
    <connection from="in3" to="out4" fromLane="0" toLane="0" via=":C_12_0" dir="r" state="m"/>
    <connection from="in3" to="out0" fromLane="0" toLane="0" via=":C_13_0" dir="R" state="m"/>
    <connection from="in3" to="out1" fromLane="0" toLane="0" via=":C_14_0" dir="s" state="m"/>
    <connection from="in3" to="out2" fromLane="0" toLane="0" via=":C_15_0" dir="l" state="m"/>
    <connection from="in4" to="out0" fromLane="0" toLane="0" via=":C_8_0" dir="r" state="m"/>
    <connection from="in4" to="out1" fromLane="0" toLane="0" via=":C_9_0" dir="R" state="m"/>
    <connection from="in4" to="out2" fromLane="0" toLane="0" via=":C_10_0" dir="s" state="m"/>
    <connection from="in4" to="out3" fromLane="0" toLane="0" via=":C_11_0" dir="l" state="m"/>

    <connection from=":C_0" to="out2" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":C_1" to="out3" fromLane="0" toLane="0" dir="R" state="M"/>
    <connection from=":C_2" to="out4" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":C_3" to="out0" fromLane="0" toLane="0" dir="l" state="M"/>
    <connection from=":C_4" to="out1" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":C_5" to="out2" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":C_6" to="out3" fromLane="0" toLane="0" via=":C_20_0" dir="L" state="m"/>
    <connection from=":C_20" to="out3" fromLane="0" toLane="0" dir="L" state="M"/>
    <connection from=":C_7" to="out4" fromLane="0" toLane="0" via=":C_21_0" dir="l" state="m"/>
    <connection from=":C_21" to="out4" fromLane="0" toLane="0" dir="l" state="M"/>
    <connection from=":C_8" to="out0" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":C_9" to="out1" fromLane="0" toLane="0" dir="R" state="M"/>
    <connection from=":C_10" to="out2" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":C_11" to="out3" fromLane="0" toLane="0" dir="l" state="M"/>
    <connection from=":C_12" to="out4" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":C_13" to="out0" fromLane="0" toLane="0" dir="R" state="M"/>
    <connection from=":C_14" to="out1" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":C_15" to="out2" fromLane="0" toLane="0" dir="l" state="M"/>
    <connection from=":C_16" to="out3" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":C_17" to="out4" fromLane="0" toLane="0" dir="R" state="M"/>
    <connection from=":C_18" to="out0" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":C_19" to="out1" fromLane="0" toLane="0" via=":C_22_0" dir="l" state="m"/>
    <connection from=":C_22" to="out1" fromLane="0" toLane="0" dir="l" state="M"/>

</net>
